"""A fake UR controller behind ur_rtde's interfaces, whose plant is the MuJoCo cell's robot.

:class:`FakeURController` stands where the UR10e's controller stands: it takes ur_rtde's
commands (:class:`FakeRTDEControl`, with ``RTDEControlInterface``'s method names, argument
order and units), applies them to the simulated arm ``latency_periods`` control periods
later (RTDE's one to a few periods between a command and its effect), advances the arm by
one period at each ``waitPeriod``, and publishes its telemetry the way UR does
(:class:`FakeRTDEReceive`: the TCP pose as ``(x, y, z, rx, ry, rz)`` with a rotation vector,
the TCP wrench in *base* coordinates). A contact force above ``max_force_n`` puts it in a
protective stop: the arm decelerates, pending commands are dropped and further motion
commands are refused (return False), as a real controller does until the stop is cleared.

:func:`ur_rtde_cell` returns a cell whose robot is a :class:`backend.hardware.URRobot` over
these fakes, so the scan controller runs unchanged through the adapter.

Not modelled: ``servoJ``'s look-ahead filter and gain, the accelerations passed to
``speedJ`` / ``speedL`` (the plant's own speed and acceleration limits act instead), the
controller's own joint-limit and speed-limit stops, network jitter.
"""

from __future__ import annotations

import datetime
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from backend.core.arrays import F64
from backend.hardware import (
    SAFETY_MODE_NORMAL,
    SAFETY_MODE_PROTECTIVE_STOP,
    SAFETY_MODE_ROBOT_EMERGENCY_STOP,
    UR10E_RANGES,
    Robot,
    RobotState,
    URRobot,
)

from .cell import SimCell
from .errors import SimError
from .faults import FaultyRobot
from .physics import SimRobot

Command = Callable[[], None]


def rotvec_from_matrix(R: F64) -> list[float]:
    """Rotation vector (3) [rad] of a rotation matrix (3, 3), angle in [0, π] (via a
    quaternion, accurate at every angle)."""
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).reshape(9))
    w, x, y, z = q.tolist()
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-15:
        return [2.0 * x, 2.0 * y, 2.0 * z]
    k = 2.0 * math.atan2(s, w) / s
    return [k * x, k * y, k * z]


class FakeURController:
    """A UR controller whose arm is a simulated robot.

    Args:
        plant: The simulated arm (``cell.robot``: the ``SimRobot``, or its fault wrapper).
        latency_periods: Control periods between a command and its effect [-] (≥ 0).
        max_force_n: Contact force (norm of the F/T force) above which the controller
            protective-stops [N].
    """

    def __init__(
        self, plant: Robot, *, latency_periods: int = 1, max_force_n: float = math.inf
    ) -> None:
        if latency_periods < 0:
            raise SimError(f"latency_periods must be ≥ 0, got {latency_periods}")
        if not max_force_n > 0.0:
            raise SimError(f"max_force_n must be positive, got {max_force_n}")
        self.plant = plant
        self.latency_periods = int(latency_periods)
        self.max_force_n = float(max_force_n)
        self.period_s = float(plant.control_period_s)
        self.cycle = 0
        """Control periods the controller has run (its clock; a plant reset does not reset it)."""
        self.connected = True
        self.protective_stopped = False
        self.emergency_stopped = False
        self.stop_force_n: float | None = None
        """The contact force [N] that caused the protective stop."""
        self.refused: list[str] = []
        """Names of the motion commands refused while stopped or disconnected."""
        self._pending: deque[tuple[int, Command]] = deque()
        self._ft_bias = np.zeros(6)
        self._cache_for: RobotState | None = None
        self._pose: list[float] = []
        self._wrench: list[float] = []

    # --- the controller's side --------------------------------------------------------
    @property
    def clock_s(self) -> float:
        """The controller's steady clock [s]."""
        return self.cycle * self.period_s

    def submit(self, name: str, command: Command) -> bool:
        """Queue a motion command to act ``latency_periods`` from now; False (refused)
        while stopped or disconnected."""
        if self.protective_stopped or self.emergency_stopped or not self.connected:
            self.refused.append(name)
            return False
        self._pending.append((self.cycle + self.latency_periods, command))
        return True

    def submit_stop(self, command: Command) -> bool:
        """Queue a deceleration (accepted in any state, like UR's stop commands)."""
        if self.connected:
            self._pending.append((self.cycle + self.latency_periods, command))
        return self.connected

    def step(self) -> RobotState:
        """Run one control period: apply the commands due, advance the arm, check the force."""
        while self._pending and self._pending[0][0] <= self.cycle:
            self._pending.popleft()[1]()
        s = self.plant.sync()
        self.cycle += 1
        f = s.wrench_tcp[:3]
        force = math.sqrt(float(np.dot(f, f)))
        if not self.protective_stopped and force > self.max_force_n:
            self.protective_stop(force)
        return s

    def protective_stop(self, force_n: float | None = None) -> None:
        """Enter a protective stop: drop pending commands, decelerate the arm."""
        self.protective_stopped = True
        self.stop_force_n = force_n
        self._pending.clear()
        self.plant.stop()

    def emergency_stop(self) -> None:
        """The emergency stop button: like a protective stop, reported as an emergency."""
        self.protective_stop()
        self.emergency_stopped = True

    def safety_mode(self) -> int:
        """UR's safety mode number (1 normal, 3 protective stop, 7 robot emergency stop)."""
        if self.emergency_stopped:
            return SAFETY_MODE_ROBOT_EMERGENCY_STOP
        return SAFETY_MODE_PROTECTIVE_STOP if self.protective_stopped else SAFETY_MODE_NORMAL

    # --- the telemetry ----------------------------------------------------------------
    def _refresh(self) -> RobotState:
        s = self.plant.state()
        if s is not self._cache_for:
            T = s.T_base_tcp
            R = T[:3, :3]
            w = s.wrench_tcp - self._ft_bias
            self._pose = T[:3, 3].tolist() + rotvec_from_matrix(R)
            self._wrench = (R @ w[:3]).tolist() + (R @ w[3:]).tolist()
            self._cache_for = s
        return s

    def tcp_pose(self) -> list[float]:
        """``getActualTCPPose``: ``(x, y, z, rx, ry, rz)`` [m, rad] in the base frame."""
        self._refresh()
        return list(self._pose)

    def tcp_force(self) -> list[float]:
        """``getActualTCPForce``: the wrench on the tool at the TCP in base coordinates."""
        self._refresh()
        return list(self._wrench)

    def zero_ft(self) -> None:
        """Subtract the current F/T reading (tcp coordinates) from later ones."""
        self._ft_bias = self.plant.state().wrench_tcp.copy()
        self._cache_for = None


class FakeRTDEControl:
    """``rtde_control.RTDEControlInterface`` on a :class:`FakeURController`."""

    def __init__(self, controller: FakeURController) -> None:
        self.c = controller

    def servoJ(
        self,
        q: list[float],
        speed: float,
        acceleration: float,
        time: float,
        lookahead_time: float,
        gain: float,
    ) -> bool:
        """Servo to joint positions (6) [rad] (UR's argument checks; gains not modelled)."""
        if not 0.03 <= lookahead_time <= 0.2:
            raise ValueError(f"lookahead_time must be within [0.03, 0.2], got {lookahead_time}")
        if not 100.0 <= gain <= 2000.0:
            raise ValueError(f"gain must be within [100, 2000], got {gain}")
        target = np.array(q, dtype=np.float64)
        if any(
            not lo <= x <= hi for x, (lo, hi) in zip(target.tolist(), UR10E_RANGES, strict=True)
        ):
            self.c.refused.append("servoJ")
            return False
        return self.c.submit("servoJ", lambda: self.c.plant.command_joint_positions(target))

    def servoStop(self, a: float = 10.0) -> bool:
        return self.c.submit_stop(self.c.plant.stop)

    def speedJ(self, qd: list[float], acceleration: float = 0.5, time: float = 0.0) -> bool:
        v = np.array(qd, dtype=np.float64)
        return self.c.submit("speedJ", lambda: self.c.plant.command_joint_velocities(v))

    def speedL(self, xd: list[float], acceleration: float = 0.25, time: float = 0.0) -> bool:
        v = np.array(xd, dtype=np.float64)
        return self.c.submit("speedL", lambda: self.c.plant.command_tcp_velocity(v))

    def speedStop(self, a: float = 10.0) -> bool:
        return self.c.submit_stop(self.c.plant.stop)

    def stopJ(self, a: float = 2.0, asynchronous: bool = False) -> None:
        self.c.submit_stop(self.c.plant.stop)

    def moveJ(
        self,
        q: list[float],
        speed: float = 1.05,
        acceleration: float = 1.4,
        asynchronous: bool = False,
    ) -> bool:
        """Joint move to ``q``; blocks (runs control periods) until the arm is there
        (within 1e-4 rad, at most 60 s); the plant's limits set the speed."""
        target = np.array(q, dtype=np.float64)
        if not self.servoJ(q, speed, acceleration, self.c.period_s, 0.1, 300.0):
            return False
        if asynchronous:
            return True
        for _ in range(int(60.0 / self.c.period_s)):
            s = self.c.step()
            if self.c.protective_stopped:
                return False
            if float(np.max(np.abs(s.q - target))) < 1e-4 and float(np.max(np.abs(s.qd))) < 1e-4:
                return True
        return False

    def initPeriod(self) -> datetime.timedelta:
        return datetime.timedelta(seconds=self.c.clock_s)

    def waitPeriod(self, t_cycle_start: datetime.timedelta) -> None:
        """Run control periods until one period after ``t_cycle_start`` (the fake's time
        passes only here)."""
        end = t_cycle_start.total_seconds() + self.c.period_s - 1e-9
        while self.c.clock_s < end:
            self.c.step()

    def zeroFtSensor(self) -> bool:
        self.c.zero_ft()
        return True

    def isConnected(self) -> bool:
        return self.c.connected

    def disconnect(self) -> None:
        self.c.connected = False


class FakeRTDEReceive:
    """``rtde_receive.RTDEReceiveInterface`` on a :class:`FakeURController`."""

    def __init__(self, controller: FakeURController) -> None:
        self.c = controller

    def getActualQ(self) -> list[float]:
        out: list[float] = self.c.plant.state().q.tolist()
        return out

    def getActualQd(self) -> list[float]:
        out: list[float] = self.c.plant.state().qd.tolist()
        return out

    def getActualTCPPose(self) -> list[float]:
        return self.c.tcp_pose()

    def getActualTCPForce(self) -> list[float]:
        return self.c.tcp_force()

    def isProtectiveStopped(self) -> bool:
        return self.c.protective_stopped

    def isEmergencyStopped(self) -> bool:
        return self.c.emergency_stopped

    def getSafetyMode(self) -> int:
        return self.c.safety_mode()

    def getTimestamp(self) -> float:
        return float(self.c.plant.state().t_s)

    def isConnected(self) -> bool:
        return self.c.connected

    def disconnect(self) -> None:
        self.c.connected = False


@dataclass
class URSimCell(SimCell):
    """A :class:`SimCell` whose robot is the UR adapter over the fake controller.

    Attributes:
        controller: The fake controller (its plant is the cell's simulated arm).
    """

    robot: URRobot  # type: ignore[assignment]  # the adapter stands where the SimRobot stood
    controller: FakeURController | None = None

    def reset_robot(self, q: ArrayLike) -> None:
        """Put the simulated arm at rest at ``q`` (6,) [rad] and re-read the adapter's state."""
        super().reset_robot(q)
        self.robot.refresh()

    def restore_robot(self, q: ArrayLike, *, force_n: float = 0.0) -> None:
        """:meth:`SimCell.restore_robot`, then re-read the adapter's state."""
        super().restore_robot(q, force_n=force_n)
        self.robot.refresh()

    @property
    def sim_robot(self) -> SimRobot:
        """The simulated arm under the fake controller."""
        plant = self.controller.plant if self.controller is not None else None
        if isinstance(plant, FaultyRobot):
            return plant.inner
        if not isinstance(plant, SimRobot):
            raise SimError("this cell's fake controller drives no SimRobot")
        return plant


def ur_rtde_cell(
    cell: SimCell,
    *,
    robot_options: dict[str, Any] | None = None,
    **controller_options: Any,
) -> URSimCell:
    """The cell with its robot replaced by a ``URRobot`` over the fake RTDE interfaces.

    Args:
        cell: A simulated cell (its robot becomes the fake controller's plant).
        robot_options: Keyword arguments of :class:`backend.hardware.URRobot` (``servo``).
        **controller_options: Keyword arguments of :class:`FakeURController`
            (``latency_periods``, ``max_force_n``).
    """
    controller = FakeURController(cell.robot, **controller_options)
    robot = URRobot(
        FakeRTDEControl(controller),
        FakeRTDEReceive(controller),
        host="fake-ur",
        control_period_s=controller.period_s,
        **(robot_options or {}),
    )
    values = {f.name: getattr(cell, f.name) for f in fields(cell)}
    values["robot"] = robot
    return URSimCell(**values, controller=controller)


__all__ = [
    "FakeRTDEControl",
    "FakeRTDEReceive",
    "FakeURController",
    "URSimCell",
    "rotvec_from_matrix",
    "ur_rtde_cell",
]
