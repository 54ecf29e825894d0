"""A UR10e behind the :class:`~backend.hardware.Robot` Protocol, over ur_rtde (RTDE, 500 Hz).

:class:`URRobot` turns the Protocol's commands into ur_rtde's streaming commands (joint
positions → ``servoJ``, joint speeds → ``speedJ``, a base-frame tcp twist → ``speedL``,
:meth:`URRobot.stop` → ``servoStop`` / ``speedStop``) and the controller's telemetry into a
:class:`RobotState`: the TCP pose's rotation vector into a (4, 4) pose, and
``getActualTCPForce`` (the external wrench at the TCP in *base* coordinates) into the tcp
frame the Protocol uses. :meth:`URRobot.sync` is ur_rtde's ``waitPeriod`` / ``initPeriod``
pair. A protective or emergency stop seen in the telemetry raises :class:`RobotStopError`;
a joint target outside the UR10e's ranges raises :class:`RobotCommandError` before anything
is sent.

:func:`connect_ur` opens both interfaces on a real controller (``pip install ur-rtde``,
imported only here, when called).
"""

from __future__ import annotations

import contextlib
import math
import socket
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from backend.core.arrays import F64

from ._protocols import RobotState
from ._ur_rtde_api import (
    RTDE_PORT,
    UR10E_JOINT_NAMES,
    UR10E_RANGES,
    HardwareError,
    RobotCommandError,
    RobotStopError,
    RTDEControl,
    RTDEReceive,
    URConnectionError,
)

RANGE_TOL_RAD = 1e-9
"""Rounding allowed outside a joint range [rad]; such a target is clamped onto it."""


@dataclass(frozen=True)
class ServoSettings:
    """The gains of ur_rtde's streaming commands.

    Attributes:
        lookahead_time_s: ``servoJ`` look-ahead [s] (UR: 0.03–0.2; smaller follows closer).
        gain: ``servoJ`` proportional gain (UR: 100–2000).
        joint_acceleration: ``speedJ`` acceleration [rad/s²].
        tool_acceleration: ``speedL`` acceleration [m/s²]; high, so the twist the scan
            controller sends each period is reached within the period.
        stop_deceleration: ``servoStop`` / ``speedStop`` deceleration [rad/s² or m/s²].
    """

    lookahead_time_s: float = 0.03
    gain: float = 600.0
    joint_acceleration: float = 5.0
    tool_acceleration: float = 5.0
    stop_deceleration: float = 2.0


def rotation_from_rotvec(r: list[float]) -> F64:
    """Rotation matrix (3, 3) of a rotation vector ``r`` (3) [rad] (Rodrigues)."""
    x, y, z = r
    th = math.sqrt(x * x + y * y + z * z)
    if th < 1e-12:
        return np.eye(3)
    kx, ky, kz = x / th, y / th, z / th
    c, s = math.cos(th), math.sin(th)
    v = 1.0 - c
    return np.array(
        [
            [c + kx * kx * v, kx * ky * v - kz * s, kx * kz * v + ky * s],
            [ky * kx * v + kz * s, c + ky * ky * v, ky * kz * v - kx * s],
            [kz * kx * v - ky * s, kz * ky * v + kx * s, c + kz * kz * v],
        ]
    )


def pose_from_ur(p: list[float]) -> F64:
    """Pose (4, 4) of a UR pose ``(x, y, z, rx, ry, rz)`` [m, rad]."""
    T = np.eye(4)
    T[:3, :3] = rotation_from_rotvec(p[3:6])
    T[:3, 3] = p[:3]
    return T


def wrench_base_to_tcp(R_base_tcp: F64, wrench_base: list[float]) -> F64:
    """A wrench (6,) at the TCP from base coordinates into tcp coordinates.

    ``getActualTCPForce`` refers the torque to the TCP already; only the coordinates turn:
    ``F_tcp = Rᵀ F_base``, ``τ_tcp = Rᵀ τ_base`` with ``R = R_base_tcp``.
    """
    w = np.asarray(wrench_base, dtype=np.float64)
    return np.concatenate([R_base_tcp.T @ w[:3], R_base_tcp.T @ w[3:]])


class URRobot:
    """A UR10e over ur_rtde (implements ``backend.hardware.Robot``).

    Commands are sent when given; the controller holds a streamed command until the next
    one (``speedJ`` / ``speedL`` with ``time = 0``, ``servoJ``'s last target). The state is
    read at each :meth:`sync` and again whenever the controller's timestamp has moved.

    Args:
        control: An ``RTDEControlInterface`` (or anything with its methods).
        receive: An ``RTDEReceiveInterface``.
        host: The controller's address (for error messages).
        control_period_s: Control period [s] (the interfaces' frequency: 500 Hz → 0.002).
        servo: Gains of the streaming commands.
    """

    def __init__(
        self,
        control: RTDEControl,
        receive: RTDEReceive,
        *,
        host: str = "ur",
        control_period_s: float = 0.002,
        servo: ServoSettings | None = None,
    ) -> None:
        if not control_period_s > 0.0:
            raise RobotCommandError(f"control period must be positive, got {control_period_s}")
        self.control = control
        self.receive = receive
        self.host = host
        self.servo = servo or ServoSettings()
        self._period = float(control_period_s)
        self._mode = "hold"
        self._lo = [lo for lo, _ in UR10E_RANGES]
        self._hi = [hi for _, hi in UR10E_RANGES]
        self._state = self._read()
        self._t_period = control.initPeriod()

    # --- Robot protocol ---------------------------------------------------------------
    @property
    def control_period_s(self) -> float:
        """Control period [s]."""
        return self._period

    def state(self) -> RobotState:
        """The latest state (re-read when the controller has published a newer one).

        Raises:
            RobotStopError: If a newer state shows a protective or emergency stop.
        """
        if self.receive.getTimestamp() != self._state.t_s:
            self._state = self._read()
        return self._state

    def command_joint_positions(self, q: NDArray[np.float64]) -> None:
        """Servo towards joint positions (6,) [rad] (``servoJ``, one period per target).

        Raises:
            RobotCommandError: If a joint of ``q`` lies outside its range; nothing is sent.
            RobotStopError: If the robot is stopped.
        """
        target = self._in_range(self._vec(q, "q"))
        s = self.servo
        self._mode = "servo"
        self._sent(
            self.control.servoJ(target, 0.0, 0.0, self._period, s.lookahead_time_s, s.gain),
            "servoJ",
        )

    def command_joint_velocities(self, qd: NDArray[np.float64]) -> None:
        """Joint speeds (6,) [rad/s] (``speedJ``, held until replaced)."""
        v = self._vec(qd, "qd")
        self._mode = "speed"
        self._sent(self.control.speedJ(v, self.servo.joint_acceleration, 0.0), "speedJ")

    def command_tcp_velocity(self, twist_base: NDArray[np.float64]) -> None:
        """TCP twist (6,) (vx, vy, vz, wx, wy, wz) in the base frame [m/s, rad/s] (``speedL``)."""
        v = self._vec(twist_base, "twist_base")
        self._mode = "speed"
        self._sent(self.control.speedL(v, self.servo.tool_acceleration, 0.0), "speedL")

    def stop(self) -> None:
        """Decelerate to rest (``servoStop`` after joint targets, else ``speedStop``)."""
        a = self.servo.stop_deceleration
        ok = self.control.servoStop(a) if self._mode == "servo" else self.control.speedStop(a)
        self._mode = "hold"
        self._sent(ok, "stop")

    def sync(self) -> RobotState:
        """Wait for the end of the control period (``waitPeriod``), start the next
        (``initPeriod``) and read the new state.

        Raises:
            RobotStopError: If the robot is in a protective or emergency stop.
            URConnectionError: If the connection was lost.
        """
        self.control.waitPeriod(self._t_period)
        self._t_period = self.control.initPeriod()
        self._state = self._read()
        return self._state

    # --- extras -----------------------------------------------------------------------
    def refresh(self) -> RobotState:
        """Read the state now (after the arm was moved outside this adapter)."""
        self._state = self._read()
        return self._state

    def move_joints(
        self, q: NDArray[np.float64], *, speed: float = 0.5, acceleration: float = 1.0
    ) -> None:
        """A blocking joint move (``moveJ``) to ``q`` (6,) [rad] at ``speed`` [rad/s] and
        ``acceleration`` [rad/s²] (a dry run, or a move outside the scan loop)."""
        target = self._in_range(self._vec(q, "q"))
        self._mode = "hold"
        self._sent(self.control.moveJ(target, speed, acceleration, False), "moveJ")
        self._state = self._read()

    def zero_ft(self) -> None:
        """Zero the built-in F/T sensor (``zeroFtSensor``), with the tool in free space."""
        self._sent(self.control.zeroFtSensor(), "zeroFtSensor")

    def close(self) -> None:
        """Stop the arm and disconnect both interfaces."""
        try:
            if self.control.isConnected():
                self.stop()
        except RobotStopError:
            pass
        finally:
            self.control.disconnect()
            self.receive.disconnect()

    # --- internals --------------------------------------------------------------------
    def _check_stop(self) -> None:
        r = self.receive
        if r.isEmergencyStopped():
            raise RobotStopError(
                "emergency_stop",
                f"the robot at {self.host} is emergency-stopped (safety mode "
                f"{r.getSafetyMode()}); release the button and reset it on the teach pendant",
                safety_mode=r.getSafetyMode(),
            )
        if r.isProtectiveStopped():
            raise RobotStopError(
                "protective_stop",
                f"the robot at {self.host} is in a protective stop (safety mode "
                f"{r.getSafetyMode()}); clear it on the teach pendant before moving it",
                safety_mode=r.getSafetyMode(),
            )

    def _read(self) -> RobotState:
        r = self.receive
        if not r.isConnected():
            raise URConnectionError(self.host, f"lost the RTDE connection to {self.host}")
        self._check_stop()
        T = pose_from_ur(r.getActualTCPPose())
        return RobotState(
            r.getTimestamp(),
            np.array(r.getActualQ(), dtype=np.float64),
            np.array(r.getActualQd(), dtype=np.float64),
            T,
            wrench_base_to_tcp(T[:3, :3], r.getActualTCPForce()),
        )

    def _sent(self, ok: bool | None, what: str) -> None:
        """Turn a refused command into the reason: a stop, a lost connection, or else."""
        if ok is None or ok:
            return
        self._check_stop()
        if not self.control.isConnected():
            raise URConnectionError(self.host, f"lost the RTDE connection to {self.host}")
        raise RobotCommandError(f"the controller at {self.host} refused {what}")

    @staticmethod
    def _vec(v: Any, name: str) -> list[float]:
        a = np.asarray(v, dtype=np.float64)
        if a.shape != (6,) or not math.isfinite(float(a.sum())):
            raise RobotCommandError(f"{name} must be 6 finite numbers, got shape {a.shape}")
        out: list[float] = a.tolist()
        return out

    def _in_range(self, q: list[float]) -> list[float]:
        for j, (x, lo, hi) in enumerate(zip(q, self._lo, self._hi, strict=True)):
            if x < lo - RANGE_TOL_RAD or x > hi + RANGE_TOL_RAD:
                raise RobotCommandError(
                    f"joint target puts the {UR10E_JOINT_NAMES[j]} joint at {x:.6g} rad, outside "
                    f"its range [{lo:.6g}, {hi:.6g}] rad (the UR10e's joint limits); not sent",
                    field=f"q[{j}]",
                )
        return [min(max(x, lo), hi) for x, lo, hi in zip(q, self._lo, self._hi, strict=True)]


class URForceTorque:
    """The UR10e's built-in F/T sensor (implements ``backend.hardware.ForceTorqueSensor``).

    Args:
        receive: An ``RTDEReceiveInterface``.
    """

    def __init__(self, receive: RTDEReceive) -> None:
        self.receive = receive

    def read_wrench(self) -> NDArray[np.float64]:
        """Wrench (6,) on the tool in the tcp frame [N, N·m] (``getActualTCPForce`` turned
        from base into tcp coordinates with ``getActualTCPPose``)."""
        R = rotation_from_rotvec(self.receive.getActualTCPPose()[3:6])
        return wrench_base_to_tcp(R, self.receive.getActualTCPForce())


def connect_ur(
    host: str,
    *,
    frequency_hz: float = 500.0,
    timeout_s: float = 2.0,
    external_control_port: int | None = None,
    servo: ServoSettings | None = None,
) -> URRobot:
    """Connect to a UR controller's RTDE interfaces and return the robot.

    The controller must be in remote control with the External Control URCap or ur_rtde's
    script upload allowed (docs/hardware.md).

    Args:
        host: The controller's host name or IP address.
        frequency_hz: RTDE frequency [Hz] (e-Series: 500).
        timeout_s: How long to wait for the RTDE port to answer [s].
        external_control_port: With the External Control URCap running on the pendant, its
            port (UR default 50002); None: ur_rtde uploads its own control script.
        servo: Gains of the streaming commands.

    Raises:
        URConnectionError: If the host does not resolve, does not answer on the RTDE
            port within ``timeout_s``, or refuses the RTDE session.
        HardwareError: If ``ur_rtde`` is not installed.
    """
    try:
        with socket.create_connection((host, RTDE_PORT), timeout=timeout_s):
            pass
    except OSError as e:
        raise URConnectionError(
            host,
            f"cannot reach the UR controller {host}:{RTDE_PORT} ({e}); check the "
            "address, the network and that the robot is powered on",
        ) from e
    try:
        import rtde_control
        import rtde_receive
    except ImportError as e:
        raise HardwareError("the UR adapter needs ur_rtde: pip install ur-rtde") from e
    receive: Any = None
    control: Any = None
    try:
        receive = rtde_receive.RTDEReceiveInterface(host, frequency_hz)
        if external_control_port is None:
            control = rtde_control.RTDEControlInterface(host, frequency_hz)
        else:
            flags = rtde_control.RTDEControlInterface.FLAG_USE_EXT_UR_CAP
            control = rtde_control.RTDEControlInterface(
                host, frequency_hz, flags, external_control_port
            )
        return URRobot(
            control, receive, host=host, control_period_s=1.0 / frequency_hz, servo=servo
        )
    except BaseException as e:
        # a refused session or an arm found stopped: close what was opened, or the next
        # connection is refused as a second RTDE client
        for interface in (control, receive):
            if interface is not None:
                with contextlib.suppress(Exception):
                    interface.disconnect()
        if isinstance(e, RuntimeError):
            raise URConnectionError(
                host,
                f"the UR controller {host} refused the RTDE session ({e}); is it in "
                "remote control, with no other RTDE client connected?",
            ) from e
        raise
