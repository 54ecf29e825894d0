"""The simulated UR10e behind :class:`backend.hardware.Robot`, at a 500 Hz control period.

The arm behaves as a position-controlled industrial arm: every control period the
commanded motion is turned into joint velocities, limited (speed, acceleration, range) and
integrated; MuJoCo steps the sprung probe and its contact in between. Time is the count of
periods (no wall clock), so a run is a pure function of its commands.

Joint ranges are the description's (UR10e: elbow ±π, the other joints ±2π). Like the real
controller, the arm refuses a position target or a start configuration outside them
(:class:`PhysicsError` naming the joint); a velocity or twist command that runs a joint
into its range stops that joint there (the joint-limit protective stop) and sets
``limit_flags.position``.

By default the arm is ideal: a command acts in the very next period, the reported
timestamps are exact multiples of the period and the joint positions are exact. The honest
plant (:mod:`sim.plant`) adds, each from its own seeded generator: a command latency of a
few periods (as RTDE's), jitter on the reported timestamps (so the controller's loop timer
sees a σ_t) and encoder noise on the reported joint positions and tcp pose.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from backend.core.arrays import F64
from backend.core.transforms import so3_exp
from backend.hardware import RobotState
from backend.robot import UR10E, RobotDescription

from .errors import PhysicsError
from .ft import SimForceTorqueSensor
from .physics_cell import PhysicsCell

Mode = Literal["hold", "position", "velocity", "tcp_velocity", "stop"]
RANGE_TOL_RAD = 1e-9
"""How far outside its range [rad] a commanded joint position may lie (rounding) before it is
refused; such a target is clamped onto the range."""


@dataclass(frozen=True)
class LimitFlags:
    """Which limits shaped the last control period's motion.

    Attributes:
        velocity: A joint speed command exceeded ``v_max`` and was scaled down.
        acceleration: The change of speed exceeded ``a_max · period`` and was scaled down.
        position: A joint reached its range limit and was stopped there.
    """

    velocity: bool = False
    acceleration: bool = False
    position: bool = False

    @property
    def any(self) -> bool:
        """True when any limit was active."""
        return self.velocity or self.acceleration or self.position


_FLAGS = {
    (v, a, p): LimitFlags(v, a, p)
    for v in (False, True)
    for a in (False, True)
    for p in (False, True)
}


def dls_joint_velocities(J: F64, twist: F64, damping: float) -> F64:
    """Damped least squares ``qd = Jᵀ (J Jᵀ + λ² I)⁻¹ twist``.

    Args:
        J: Jacobian (6, 6) [v; ω] in the base frame.
        twist: Desired tcp twist (6,) [m/s, rad/s].
        damping: λ [-]; bounds joint speeds near singularities.
    """
    A = J @ J.T + (damping**2) * np.eye(6)
    return np.asarray(J.T @ np.linalg.solve(A, twist), dtype=np.float64)


class SimRobot:
    """A simulated arm in a :class:`PhysicsCell` (implements ``backend.hardware.Robot``).

    Args:
        cell: The physics cell to drive.
        q0: Initial joint positions (6,) [rad].
        seed: Seed of the F/T sensor noise.
        control_period_s: Control period [s] (UR RTDE: 0.002).
        robot: Arm description (limits).
        dls_damping: Damping λ of the Cartesian velocity solve.
        ft_noise: (σ_force [N], σ_torque [N·m]) of the F/T sensor.
        ft_bias: 1σ (force [N], torque [N·m]) of the F/T sensor's per-run bias.
        ft_drift: Random-walk intensity (force [N/√s], torque [N·m/√s]) of its drift.
        latency_periods: Control periods between a command and the period it acts in [-].
        timestamp_jitter_s: 1σ of the reported period ``Δt_s`` [s] (timestamps
            ``k·T + e_k`` with ``e_k`` white, σ/√2, clipped to ±0.4 T).
        encoder_sigma_rad: 1σ of the joint encoder noise on the reported ``q`` [rad]
            (the reported tcp pose follows it through the Jacobian).
        plant_seed: Seed of the latency-free plant imperfections (bias, drift, jitter,
            encoder noise); independent of ``seed``.
    """

    def __init__(
        self,
        cell: PhysicsCell,
        *,
        q0: ArrayLike | None = None,
        seed: int = 0,
        control_period_s: float = 0.002,
        robot: RobotDescription = UR10E,
        dls_damping: float = 0.01,
        ft_noise: tuple[float, float] = (0.05, 0.002),
        ft_bias: tuple[float, float] = (0.0, 0.0),
        ft_drift: tuple[float, float] = (0.0, 0.0),
        latency_periods: int = 0,
        timestamp_jitter_s: float = 0.0,
        encoder_sigma_rad: float = 0.0,
        plant_seed: int = 1,
    ) -> None:
        n = round(control_period_s / cell.timestep_s)
        if n < 1 or abs(n * cell.timestep_s - control_period_s) > 1e-12:
            raise PhysicsError(
                f"control period must be a multiple of the physics step {cell.timestep_s} s, "
                f"got {control_period_s}"
            )
        self.cell = cell
        self._period = float(control_period_s)
        self.robot = robot
        self.dls_damping = dls_damping
        self._q_lo = robot.q_min.tolist()
        self._q_hi = robot.q_max.tolist()
        self._inv_vmax = (1.0 / robot.v_max).tolist()
        self._inv_dv = (1.0 / (robot.a_max * self._period)).tolist()
        # The tcp Jacobian straight into (6, nv) and BLAS on it needs the arm dofs first and
        # the probe's slide outside the tcp's chain (its Jacobian column is then zero).
        m = cell.model
        chain: set[int] = set()
        b = int(m.site_bodyid[cell.tcp_site_id])
        while b > 0:
            chain.update(range(m.body_dofadr[b], m.body_dofadr[b] + m.body_dofnum[b]))
            b = int(m.body_parentid[b])
        self._fast_dls = (
            np.array_equal(cell.arm_dof_adr, np.arange(6)) and cell.probe_dof_adr not in chain
        )
        self._J = np.zeros((6, m.nv))
        self._A = np.zeros((6, 6))
        self._A_flat = self._A.reshape(-1)
        self._lam2 = (dls_damping**2 * np.eye(6)).reshape(-1)
        self._y = np.zeros(6)
        self._qd_full = np.zeros(m.nv)
        if latency_periods < 0 or timestamp_jitter_s < 0.0 or encoder_sigma_rad < 0.0:
            raise PhysicsError("latency, timestamp jitter and encoder noise must be ≥ 0")
        self.ft = SimForceTorqueSensor(
            cell,
            seed=seed,
            sigma_force_n=ft_noise[0],
            sigma_torque_nm=ft_noise[1],
            bias=ft_bias,
            drift=ft_drift,
            period_s=control_period_s,
            drift_seed=plant_seed,
        )
        self.latency_periods = int(latency_periods)
        self.timestamp_jitter_s = float(timestamp_jitter_s)
        self.encoder_sigma_rad = float(encoder_sigma_rad)
        self._plant_rng = np.random.default_rng([plant_seed, 0x504C414E54])
        self._pending: deque[tuple[int, Mode, F64]] = deque()
        self._callbacks: list[Callable[[RobotState], None]] = []
        self._q: F64 = np.zeros(6)
        self._qd: F64 = np.zeros(6)
        self._mode: Mode = "hold"
        self._target: F64 = np.zeros(6)
        self._target_list: list[float] = [0.0] * 6
        self._cycle = 0
        self.limit_flags = LimitFlags()
        self.limit_events = 0
        self.reset(np.zeros(6) if q0 is None else q0)

    # --- Robot protocol ---------------------------------------------------------------
    @property
    def control_period_s(self) -> float:
        """Control period [s]."""
        return self._period

    def state(self) -> RobotState:
        """The state after the last :meth:`sync`."""
        return self._state

    def command_joint_positions(self, q: NDArray[np.float64]) -> None:
        """Servo towards joint positions (6,) [rad] as fast as the limits allow.

        Raises:
            PhysicsError: If a joint of ``q`` lies outside its range (beyond 1e-9 rad).
        """
        self._command("position", self._in_range(self._vec(q, "q"), "target"))

    def command_joint_velocities(self, qd: NDArray[np.float64]) -> None:
        """Joint speeds (6,) [rad/s]."""
        self._command("velocity", self._vec(qd, "qd"))

    def command_tcp_velocity(self, twist_base: NDArray[np.float64]) -> None:
        """TCP twist (6,) (vx, vy, vz, wx, wy, wz) in the base frame [m/s, rad/s] (DLS)."""
        self._command("tcp_velocity", self._vec(twist_base, "twist_base"))

    def stop(self) -> None:
        """Decelerate to rest at the acceleration limit (protective stop)."""
        self._command("stop", np.zeros(6))

    def sync(self) -> RobotState:
        """Advance one control period and return the new state."""
        T = self._period
        while self._pending and self._pending[0][0] <= self._cycle:
            _, mode, target = self._pending.popleft()
            self._apply(mode, target)
        qd, vel, acc = self._limit(self._desired_velocity())
        q0 = self._q
        q1 = q0 + qd * T
        pos = False
        if any(
            x < lo or x > hi for x, lo, hi in zip(q1.tolist(), self._q_lo, self._q_hi, strict=True)
        ):
            lo, hi = self.robot.q_min, self.robot.q_max
            out = (q1 < lo) | (q1 > hi)
            q1 = np.clip(q1, lo, hi)
            qd = np.where(out, (q1 - q0) / T, qd)
            self._qd_list = qd.tolist()
            pos = True
        self.cell.advance(q0, qd, T, q1)
        self._q, self._qd = q1, qd
        self.limit_flags = _FLAGS[vel, acc, pos]
        if vel or acc or pos:
            self.limit_events += 1
        self._cycle += 1
        self._state = self._make_state()
        for cb in self._callbacks:
            cb(self._state)
        return self._state

    # --- extras -----------------------------------------------------------------------
    def reset(self, q: ArrayLike) -> None:
        """Put the arm at rest at ``q`` (6,) [rad], time zero, holding position.

        Raises:
            PhysicsError: If a joint of ``q`` lies outside its range (beyond 1e-9 rad).
        """
        self._q = self._in_range(self._vec(q, "q"), "configuration")
        self._qd = np.zeros(6)
        self._qd_list = [0.0] * 6
        self._mode = "hold"
        self._target = self._q.copy()
        self._pending.clear()
        self._cycle = 0
        self.limit_flags = _FLAGS[False, False, False]
        self.limit_events = 0
        self.cell.reset(self._q)
        self._state = self._make_state()

    def pose_fn(self, frame: Literal["tcp", "flange", "face"] = "tcp") -> Callable[[], F64]:
        """A callable returning the current pose (4, 4) of a frame in the base frame.

        Hand it to the laser array or UT probe models that take a pose callable.
        """
        getters = {
            "tcp": self.cell.T_base_tcp,
            "flange": self.cell.T_base_flange,
            "face": self.cell.T_base_face,
        }
        if frame not in getters:
            raise PhysicsError(f"frame must be one of {sorted(getters)}, got {frame!r}")
        return getters[frame]

    def add_sync_callback(self, fn: Callable[[RobotState], None]) -> None:
        """Call ``fn(state)`` after every control period (sensor sampling hooks)."""
        self._callbacks.append(fn)

    @property
    def cycle(self) -> int:
        """Control periods since the last reset."""
        return self._cycle

    # --- internals --------------------------------------------------------------------
    def _command(self, mode: Mode, target: F64) -> None:
        """Act on a command now (no latency) or queue it for ``latency_periods`` on."""
        if self.latency_periods == 0:
            self._apply(mode, target)
        else:
            self._pending.append((self._cycle + self.latency_periods, mode, target))

    def _apply(self, mode: Mode, target: F64) -> None:
        self._mode, self._target = mode, target
        if mode == "velocity":
            self._target_list = target.tolist()

    @staticmethod
    def _vec(v: ArrayLike, name: str) -> F64:
        a = np.array(v, dtype=np.float64)
        if a.shape != (6,) or not math.isfinite(a.sum()):
            raise PhysicsError(f"{name} must be 6 finite numbers, got shape {a.shape}")
        return a

    def _in_range(self, q: F64, what: str) -> F64:
        """``q`` clamped onto the joint ranges; an error naming the joint if it is outside."""
        lo, hi = self.robot.q_min, self.robot.q_max
        bad = np.flatnonzero((q < lo - RANGE_TOL_RAD) | (q > hi + RANGE_TOL_RAD))
        if bad.size:
            j = int(bad[0])
            raise PhysicsError(
                f"{what} puts {self.robot.joint_names[j]} at {q[j]:.6g} rad, outside its range "
                f"[{lo[j]:.6g}, {hi[j]:.6g}] rad (the {self.robot.name}'s joint limits)",
                field=self.robot.joint_names[j],
            )
        return np.clip(q, lo, hi)

    def _desired_velocity(self) -> list[float]:
        if self._mode == "velocity":
            return self._target_list
        if self._mode == "tcp_velocity":
            return self._dls(self._target)
        if self._mode == "position":
            # The fastest speed that can still brake to rest at the target.
            e = self._target - self._q
            a = self.robot.a_max
            v = np.sign(e) * np.minimum(np.abs(e) / self._period, np.sqrt(2.0 * a * np.abs(e)))
            return list(v.tolist())
        return [0.0] * 6  # hold, stop

    def _dls(self, twist: F64) -> list[float]:
        """:func:`dls_joint_velocities` at the tcp, with MuJoCo's BLAS on preallocated buffers."""
        cell = self.cell
        if not self._fast_dls:
            return list(dls_joint_velocities(cell.tcp_jacobian(), twist, self.dls_damping).tolist())
        J, A = self._J, self._A
        mujoco.mj_jacSite(cell.model, cell.data, J[:3], J[3:], cell.tcp_site_id)
        mujoco.mju_mulMatMatT(A, J, J)  # the probe's column is zero: = J_arm J_armᵀ
        mujoco.mju_addTo(self._A_flat, self._lam2)
        mujoco.mju_cholFactor(A, 0.0)
        mujoco.mju_cholSolve(self._y, A, twist)
        mujoco.mju_mulMatTVec(self._qd_full, J, self._y)
        qd: list[float] = self._qd_full.tolist()[:6]
        return qd

    def _limit(self, c: list[float]) -> tuple[F64, bool, bool]:
        """Scale a command uniformly (keeps Cartesian direction) into the speed/accel limits.

        Args:
            c: Commanded joint speeds (6 floats) [rad/s].

        Returns:
            The limited joint speeds (6,) and whether the speed / acceleration limit acted.
        """
        r = max(abs(x) * k for x, k in zip(c, self._inv_vmax, strict=True))
        vel = r > 1.0
        if vel:
            c = [x / r for x in c]
        prev = self._qd_list
        dq = [x - p for x, p in zip(c, prev, strict=True)]
        r = max(abs(x) * k for x, k in zip(dq, self._inv_dv, strict=True))
        acc = r > 1.0
        if acc:
            c = [p + x / r for x, p in zip(dq, prev, strict=True)]
        self._qd_list = c
        return np.array(c), vel, acc

    def _make_state(self) -> RobotState:
        T = self.cell.T_base_tcp()
        w = self.ft.read_wrench(T)
        t = self._cycle * self._period
        q = self._q.copy()
        if self.timestamp_jitter_s > 0.0 and self._cycle > 0:
            e = self._plant_rng.standard_normal() * self.timestamp_jitter_s / math.sqrt(2.0)
            t += min(max(e, -0.4 * self._period), 0.4 * self._period)
        if self.encoder_sigma_rad > 0.0:
            dq = self._plant_rng.standard_normal(6) * self.encoder_sigma_rad
            J = self.cell.tcp_jacobian()
            T = T.copy()
            T[:3, 3] += J[:3] @ dq
            T[:3, :3] = so3_exp(J[3:] @ dq) @ T[:3, :3]
            q = q + dq
        return RobotState(t, q, self._qd.copy(), T, w)
