"""One period of the contact-scan loop and the arm motions streamed through it.

:class:`ControlLoop` owns what every control period does (SPEC §5.6): send a twist or a
joint set-point, wait one period, read the arm, the F/T sensor and the lasers, record the
period, check the protective-stop limits and the caller's cancellation. On top of that
period it computes the control terms (PI normal force, laser-plane orientation correction
with the plan's yaw, UT firing on travel) and the free motions a scan is made of: joint
moves, planned joint paths, Cartesian free moves and the retract.
:class:`~backend.control.scanner.ContactScanner` strings these into the scan's stages.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from backend.core.arrays import F64
from backend.core.transforms import so3_log
from backend.hardware import LaserArray, LaserReading, Robot, RobotState, UltrasonicProbe
from backend.robot import UR10E, load_tool_calibration

from .acquisition import TriggeredProbe
from .config import ScanConfig
from .errors import ControlError, ProtectiveStopError
from .force import PIState, compliant_velocity, normal_force_n, pi_force_step
from .laser_filter import LaserPlaneFilter, angle_between
from .orientation import (
    damped_angular_velocity,
    laser_plane_normal_tcp,
    normal_correction,
)
from .plan import ScanPlan
from .recorder import Recorder
from .safety import check_limits
from .timing import LoopTimer

ProgressFn = Callable[[int, int, str], None]
"""Called with (waypoint index, waypoint count, stage)."""
StateFn = Callable[[RobotState, float], None]
"""Called with the state of a period and the pressing force [N]."""


class ControlLoop:
    """The period-by-period machinery of a contact scan, on the hardware Protocols.

    Args:
        robot: The arm (its ``wrench_tcp`` is the F/T reading).
        lasers: The three laser distance sensors.
        probe: UT probe fired along the path, or None.
        config: Parameters.
        tool: Tool calibration name (for the IK of the standoff pose).
        on_progress: Called with (waypoint index, waypoint count, stage) on changes.
        on_state: Called every period with the state and the pressing force [N].
        check: Called every ``config.check_every`` periods; an exception it raises
            retracts the tool and propagates (job cancellation).
    """

    def __init__(
        self,
        robot: Robot,
        lasers: LaserArray,
        probe: UltrasonicProbe | None = None,
        *,
        config: ScanConfig | None = None,
        tool: str = "cw_probe",
        on_progress: ProgressFn | None = None,
        on_state: StateFn | None = None,
        check: Callable[[], None] | None = None,
    ) -> None:
        self.robot = robot
        self.lasers = lasers
        self.probe = probe
        self.cfg = config or ScanConfig()
        self.tool = load_tool_calibration(tool)
        self.on_progress = on_progress
        self.on_state = on_state
        self.check = check
        self.timer = LoopTimer(robot.control_period_s)
        self.rec = Recorder()
        self._pi = PIState()
        self._lost_s = 0.0
        self._wp = 0
        self._seg = 0
        self._n = 0
        self._stage = "approach"
        self._last_fire: F64 | None = None
        self._cycles = 0
        self._laser: LaserReading | None = None
        self._triggered = probe if isinstance(probe, TriggeredProbe) else None
        self._filter = LaserPlaneFilter(math.radians(self.cfg.laser_jump_deg))
        self._plan: ScanPlan | None = None
        self._shots: list[tuple[float, int, int]] = []
        self._mark = (0, 0)  # recorder rows and A-scans at the last segment checkpoint
        self._clear = False  # at rest clear of the surface: a stop needs no retract
        self.resume_lift_m = 0.0
        """How far a resumed scan lifted off before moving [m]."""

    # --- one period -------------------------------------------------------------------
    def _progress(self, stage: str) -> None:
        if stage != self._stage:
            self._stage = stage
            if self.on_progress is not None:
                self.on_progress(self._wp, self._n, stage)

    def _step(self, twist: F64 | None, *, compute_s: float, guard: str = "free") -> RobotState:
        """Send a twist (None: keep the last command), wait a period, read, record, check.

        ``guard``: ``"free"`` checks over-force only; ``"contact"`` all limits.
        """
        prev = self.robot.state()
        if twist is not None:
            self.robot.command_tcp_velocity(twist)
        s = self.robot.sync()
        self.timer.add(s.t_s - prev.t_s)
        self._laser = self.lasers.read()
        f = normal_force_n(s.wrench_tcp)
        contact = f > self.cfg.safety.contact_force_n
        self._lost_s = 0.0 if contact else self._lost_s + (s.t_s - prev.t_s)
        self.rec.add(
            s,
            self._laser,
            contact=contact,
            waypoint=self._wp,
            stage=self._stage,
            twist=np.zeros(6) if twist is None else twist,
            compute_s=compute_s,
        )
        if self.on_state is not None:
            self.on_state(s, f)
        self._cycles += 1
        if self.check is not None and self._cycles % self.cfg.check_every == 0:
            self.check()
        lim = self.cfg.safety
        if guard == "contact":
            v = (s.T_base_tcp[:3, 3] - prev.T_base_tcp[:3, 3]) / max(s.t_s - prev.t_s, 1e-9)
            hit = check_limits(
                force_n=f,
                q=s.q,
                qd=s.qd,
                tcp_speed_m_s=math.sqrt(float(np.dot(v, v))),
                lost_for_s=self._lost_s,
                limits=lim,
            )
            if hit is not None:
                raise ProtectiveStopError(*hit)
        elif guard == "free" and f > lim.max_force_n:
            raise ProtectiveStopError(
                "over_force", f"force {f:.1f} N above the limit {lim.max_force_n:g} N"
            )
        return s

    def _orientation_rate(self, s: RobotState) -> F64:
        """ω̂ from the laser plane and the plan's yaw; with fewer than three plausible
        returns the normal is held unless the tool is more than ``hold_fallback_deg`` off
        the plan's tool axis.

        The lasers fix the tool axis; the turn about it follows the plan's tool x (the
        pose the planner checked), so the tool does not drift in yaw along a sweep.
        """
        R = s.T_base_tcp[:3, :3]
        n_tcp = None if self._laser is None else laser_plane_normal_tcp(self._laser.points_tcp)
        if n_tcp is not None and not self._filter.accept(R @ n_tcp):
            n_tcp = None
        if n_tcp is None:
            n_plan = self._planned_normal()
            if n_plan is not None and angle_between(R[:, 2], -n_plan) > math.radians(
                self.cfg.hold_fallback_deg
            ):
                n_tcp = R.T @ n_plan
        w = np.zeros(3) if n_tcp is None else normal_correction(R, n_tcp)
        w = w + self._yaw_error(R) * R[:, 2]
        if not w.any():
            return w
        return damped_angular_velocity(
            w,
            self.timer.mean_s,
            self.timer.std_s,
            gain=self.cfg.orientation_gain,
            max_rate_rad_s=self.cfg.max_angular_rate_rad_s,
        )

    def _yaw_error(self, R: F64) -> float:
        """Turn [rad] about the current tool z from its x to the plan's tool x for the
        current waypoint. Only for plans whose in-contact steps the planner checked
        (version 2: continuous yaw along the snake); 0 for others, which hold the yaw."""
        p = self._plan
        if p is None or p.tool_poses is None or p.transfers is None or self._wp >= len(p):
            return 0.0
        z = R[:, 2]
        xp = p.tool_poses[self._wp][:3, 0]
        xp = xp - float(np.dot(xp, z)) * z
        if float(np.dot(xp, xp)) < 1e-12:
            return 0.0
        x = R[:, 0]
        return math.atan2(float(np.dot(z, np.cross(x, xp))), float(np.dot(x, xp)))

    def _planned_normal(self) -> F64 | None:
        """Outward normal (3,) the plan gives for the current waypoint (tool poses first)."""
        p = self._plan
        if p is None or self._wp >= len(p):
            return None
        n: F64 = (
            -p.tool_poses[self._wp][:3, 2] if p.tool_poses is not None else p.normals_base[self._wp]
        )
        return n

    def _force_velocity(self, s: RobotState) -> F64:
        f = normal_force_n(s.wrench_tcp)
        v, self._pi = pi_force_step(f, self._pi, self.timer.mean_s, self.cfg.force)
        return compliant_velocity(v, s.T_base_tcp[:3, 2])

    def _maybe_fire(self, s: RobotState) -> None:
        if self.probe is None or normal_force_n(s.wrench_tcp) <= self.cfg.safety.contact_force_n:
            return
        p = s.T_base_tcp[:3, 3]
        if (
            self._last_fire is not None
            and float(np.dot(p - self._last_fire, p - self._last_fire)) < self.cfg.ut_spacing_m**2
        ):
            return
        self._last_fire = p.copy()
        if self._triggered is not None:
            self._triggered.trigger()
            self._shots.append((s.t_s, self._wp, self._seg))
        else:
            self.rec.add_ascan(self.probe.fire(), t_s=s.t_s, waypoint=self._wp, segment=self._seg)

    def _collect_shots(self) -> None:
        """Read the acquisition buffer of a triggered probe into the recorder."""
        if self._triggered is None or not self._shots:
            return
        scans = self._triggered.collect()
        if len(scans) != len(self._shots):
            raise ControlError(
                f"the probe returned {len(scans)} A-scans for {len(self._shots)} triggers"
            )
        for a, (t, wp, seg) in zip(scans, self._shots, strict=True):
            self.rec.add_ascan(a, t_s=t, waypoint=wp, segment=seg)
        self._shots = []

    # --- motions ---------------------------------------------------------------------
    def _joint_move(self, q: F64) -> None:
        """Joint-space line to ``q``, streamed as a trapezoidal-velocity set-point.

        Uses half the joint speed and acceleration limits, so the servo tracks the
        set-point closely and stops at the goal without overshoot.
        """
        q0 = self.robot.state().q.copy()
        dq = np.asarray(q, dtype=np.float64) - q0
        v = 0.5 * UR10E.v_max
        a = 0.5 * UR10E.a_max
        # Per joint: time of a trapezoid (or triangle) profile; all joints share the slowest.
        d = np.abs(dq)
        t_tri = 2.0 * np.sqrt(d / a)
        t_trap = d / v + v / a
        T = float(np.max(np.where(d < v * v / a, t_tri, t_trap), initial=0.0))
        period = self.robot.control_period_s
        n = max(1, int(np.ceil(T / period)))
        tau = np.arange(1, n + 1) / n
        # Smoothstep profile in [0, 1] with zero end velocities (C¹), scaled to the slowest joint.
        prof = tau * tau * (3.0 - 2.0 * tau)
        for u in prof:
            self.robot.command_joint_positions(q0 + u * dq)
            self._step(None, compute_s=0.0)
        self._settle_at(q, failure="approach did not reach its configuration")

    def _follow(self, path: F64, times: F64, scale: float) -> None:
        """Stream a planned, timed joint path (its synchronised trapezoids), then wait
        until the arm is at its last vertex."""
        from backend.planning import sample_trajectory

        period = self.robot.control_period_s
        t = np.arange(1, int(np.ceil(times[-1] / period)) + 1) * period
        for q in sample_trajectory(path, times, t, scale=scale):
            self.robot.command_joint_positions(q)
            self._step(None, compute_s=0.0)
        self.robot.command_joint_positions(path[-1])
        self._settle_at(path[-1], failure="the arm did not reach the planned configuration")

    def _settle_at(self, q: F64, *, failure: str) -> None:
        """Hold the last set-point until the arm is within ``approach_tolerance_rad`` of
        ``q``; a protective stop with the message ``failure`` after 2 s [simulated]."""
        t_end = self.robot.state().t_s + 2.0
        while True:
            s = self._step(None, compute_s=0.0)
            if np.max(np.abs(s.q - q)) < self.cfg.approach_tolerance_rad:
                return
            if s.t_s > t_end:
                raise ProtectiveStopError("timeout", failure)

    def _check_at(self, q: F64, what: str, tolerance_rad: float) -> None:
        """Refuse to go on when the arm is not where the plan's next motion starts."""
        now = self.robot.state().q
        dev = float(np.max(np.abs(now - q)))
        if dev > tolerance_rad:
            raise ProtectiveStopError(
                "deviation",
                f"the arm is {dev:.3f} rad from where the plan's {what} starts "
                f"(tolerance {tolerance_rad:g} rad); it was checked from there only",
            )

    def _free_move(self, T_target: F64) -> None:
        """Cartesian P-move to a pose (free space), over-force guarded."""
        t_end = self.robot.state().t_s + self.cfg.max_stage_s
        while True:
            s = self.robot.state()
            c0 = time.perf_counter()
            dp = T_target[:3, 3] - s.T_base_tcp[:3, 3]
            w = so3_log(T_target[:3, :3] @ s.T_base_tcp[:3, :3].T)
            if np.linalg.norm(dp) < 2e-4 and np.linalg.norm(w) < 2e-3:
                return
            v = 5.0 * dp
            vn = math.sqrt(float(np.dot(v, v)))
            if vn > self.cfg.free_speed_m_s:
                v *= self.cfg.free_speed_m_s / vn
            wr = 5.0 * w
            wn = float(np.linalg.norm(wr))
            if wn > 0.5:
                wr *= 0.5 / wn
            self._step(np.concatenate([v, wr]), compute_s=time.perf_counter() - c0)
            if s.t_s > t_end:
                raise ProtectiveStopError("timeout", "free move did not reach its pose")

    def _retract_motion(self) -> None:
        lim = self.cfg.safety
        s = self.robot.state()
        z = s.T_base_tcp[:3, 2].copy()
        n = max(1, round(lim.retract_m / lim.retract_speed_m_s / self.robot.control_period_s))
        twist = np.concatenate([-lim.retract_speed_m_s * z, np.zeros(3)])
        for _ in range(n):
            self._step(twist, compute_s=0.0, guard="none")
        self.robot.stop()
        for _ in range(int(0.5 / self.robot.control_period_s)):
            s = self._step(None, compute_s=0.0, guard="none")
            if np.max(np.abs(s.qd)) < 1e-4:
                break

    def _safe_retract(self) -> None:
        """Protective stop: decelerate to rest, then retract along the normal."""
        self._stage = "retract"
        self.robot.stop()
        saved, self.check = self.check, None
        try:
            for _ in range(int(1.0 / self.robot.control_period_s)):
                s = self._step(None, compute_s=0.0, guard="none")
                if np.max(np.abs(s.qd)) < 1e-4:
                    break
            self._retract_motion()
        finally:
            self.check = saved

    @property
    def stats(self) -> dict[str, Any]:
        """Loop-time statistics of the simulated control periods [s]."""
        return {"loop_mean_s": self.timer.mean_s, "loop_std_s": self.timer.std_s}
