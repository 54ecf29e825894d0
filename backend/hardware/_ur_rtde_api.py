"""The part of ``ur_rtde``'s Python API (``rtde_control`` / ``rtde_receive``) the UR adapter uses.

Typing Protocols with ur_rtde's own method names, argument order and units (ur_rtde 1.6,
https://sdurobotics.gitlab.io/ur_rtde/), so the adapter type-checks against the real
interfaces without importing them, and the fake in ``sim.fake_rtde`` is held to the same
signatures. Units as UR documents them: joints [rad, rad/s, rad/s²], Cartesian [m, m/s,
m/s²], poses ``(x, y, z, rx, ry, rz)`` with ``(rx, ry, rz)`` a rotation vector (axis·angle
[rad]) in the robot base frame, wrenches ``(Fx, Fy, Fz, Tx, Ty, Tz)`` [N, N·m].

Also here: the adapter's errors and the UR10e's joint ranges.
"""

from __future__ import annotations

import datetime
import math
from typing import Protocol

from backend.core.errors import HullscanError

UR10E_RANGES: tuple[tuple[float, float], ...] = (
    (-2.0 * math.pi, 2.0 * math.pi),
    (-2.0 * math.pi, 2.0 * math.pi),
    (-math.pi, math.pi),
    (-2.0 * math.pi, 2.0 * math.pi),
    (-2.0 * math.pi, 2.0 * math.pi),
    (-2.0 * math.pi, 2.0 * math.pi),
)
"""UR10e joint ranges ``(lo, hi)`` [rad], base to wrist 3: the elbow ±π, the others ±2π.

``backend.hardware`` sits below ``backend.robot`` in the layer order, so this repeats the
numbers of ``backend.robot.UR10E.q_min/q_max`` (a test keeps the two equal)."""

UR10E_JOINT_NAMES = ("base", "shoulder", "elbow", "wrist 1", "wrist 2", "wrist 3")
"""The joints' names as the teach pendant shows them."""

RTDE_PORT = 30004
"""TCP port of the controller's RTDE server."""

SAFETY_MODE_NORMAL = 1
"""``getSafetyMode()`` in normal operation (UR: 1 NORMAL, 2 REDUCED, 3 PROTECTIVE_STOP,
4 RECOVERY, 5 SAFEGUARD_STOP, 6 SYSTEM_EMERGENCY_STOP, 7 ROBOT_EMERGENCY_STOP, 8 VIOLATION,
9 FAULT)."""
SAFETY_MODE_PROTECTIVE_STOP = 3
"""``getSafetyMode()`` in a protective stop."""
SAFETY_MODE_ROBOT_EMERGENCY_STOP = 7
"""``getSafetyMode()`` after the robot's emergency stop button."""


class HardwareError(HullscanError):
    """Base class of the errors of the hardware adapters."""


class URConnectionError(HardwareError):
    """The UR controller cannot be reached, or the connection to it was lost.

    Attributes:
        host: The controller's host name or address.
    """

    def __init__(self, host: str, message: str) -> None:
        super().__init__(message, field="host")
        self.host = host


class RobotStopError(HardwareError):
    """The robot is in a protective or emergency stop; it takes no commands until cleared.

    Attributes:
        reason: ``"protective_stop"`` or ``"emergency_stop"``.
        safety_mode: The controller's safety mode (``getSafetyMode()``).
    """

    def __init__(self, reason: str, message: str, *, safety_mode: int) -> None:
        super().__init__(message)
        self.reason = reason
        self.safety_mode = safety_mode


class RobotCommandError(HardwareError):
    """A command was refused (outside the joint ranges, malformed, or refused by the
    controller); nothing was sent."""


class RTDEControl(Protocol):
    """The used subset of ``rtde_control.RTDEControlInterface``.

    Every motion command returns True when the controller accepted it (False, e.g., in a
    protective stop or when the control script is not running).
    """

    def servoJ(
        self,
        q: list[float],
        speed: float,
        acceleration: float,
        time: float,
        lookahead_time: float,
        gain: float,
    ) -> bool:
        """Servo to joint positions ``q`` (6) [rad] within ``time`` [s]; ``speed`` and
        ``acceleration`` are unused by UR; ``lookahead_time`` [s] in [0.03, 0.2] smooths,
        ``gain`` in [100, 2000] is the proportional gain."""
        ...

    def servoStop(self, a: float = 10.0) -> bool:
        """Leave servo mode, decelerating at ``a`` [rad/s²]."""
        ...

    def speedJ(self, qd: list[float], acceleration: float = 0.5, time: float = 0.0) -> bool:
        """Joint speeds ``qd`` (6) [rad/s], reached at ``acceleration`` [rad/s²] of the
        leading axis; held until replaced when ``time`` [s] is 0."""
        ...

    def speedL(self, xd: list[float], acceleration: float = 0.25, time: float = 0.0) -> bool:
        """Tool speed ``xd`` (vx, vy, vz, wx, wy, wz) in the base frame [m/s, rad/s],
        reached at ``acceleration`` [m/s²]; held until replaced when ``time`` [s] is 0."""
        ...

    def speedStop(self, a: float = 10.0) -> bool:
        """Leave speed mode, decelerating at ``a`` [m/s² after speedL, rad/s² after speedJ]."""
        ...

    def stopJ(self, a: float = 2.0, asynchronous: bool = False) -> None:
        """Decelerate the joints to rest at ``a`` [rad/s²]."""
        ...

    def moveJ(
        self,
        q: list[float],
        speed: float = 1.05,
        acceleration: float = 1.4,
        asynchronous: bool = False,
    ) -> bool:
        """Move linearly in joint space to ``q`` (6) [rad] at ``speed`` [rad/s] and
        ``acceleration`` [rad/s²]; blocks until there unless ``asynchronous``."""
        ...

    def initPeriod(self) -> datetime.timedelta:
        """The start of a control period (a steady-clock time)."""
        ...

    def waitPeriod(self, t_cycle_start: datetime.timedelta) -> None:
        """Sleep until one period (1 / ``frequency``) after ``t_cycle_start``."""
        ...

    def zeroFtSensor(self) -> bool:
        """Zero the built-in F/T sensor (subtract the current reading from later ones)."""
        ...

    def isConnected(self) -> bool: ...

    def disconnect(self) -> None: ...


class RTDEReceive(Protocol):
    """The used subset of ``rtde_receive.RTDEReceiveInterface``."""

    def getActualQ(self) -> list[float]:
        """Joint positions (6) [rad]."""
        ...

    def getActualQd(self) -> list[float]:
        """Joint velocities (6) [rad/s]."""
        ...

    def getActualTCPPose(self) -> list[float]:
        """TCP pose ``(x, y, z, rx, ry, rz)`` in the base frame [m, rad (rotation vector)]."""
        ...

    def getActualTCPForce(self) -> list[float]:
        """External wrench at the TCP ``(Fx, Fy, Fz, Tx, Ty, Tz)`` [N, N·m], expressed in
        the base frame (payload compensated)."""
        ...

    def isProtectiveStopped(self) -> bool: ...

    def isEmergencyStopped(self) -> bool: ...

    def getSafetyMode(self) -> int:
        """The safety mode (see :data:`SAFETY_MODE_NORMAL`)."""
        ...

    def getTimestamp(self) -> float:
        """Time since the controller started [s]."""
        ...

    def isConnected(self) -> bool: ...

    def disconnect(self) -> None: ...
