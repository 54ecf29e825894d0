"""Hardware Protocols and the values they exchange.

Everything is SI (m, rad, s, N). Frames follow SPEC §3: ``base`` is the robot
base of the current station, ``tcp`` the probe contact centre with z into the
part, ``camera`` optical (z forward, x right, y down).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics.

    Attributes:
        width: Image width [px].
        height: Image height [px].
        K: Camera matrix (3, 3) [px].
    """

    width: int
    height: int
    K: NDArray[np.float64]


@dataclass(frozen=True)
class RGBDFrame:
    """One aligned colour + depth capture.

    Attributes:
        rgb: Colour image (H, W, 3) uint8.
        depth_m: Depth along the optical axis (H, W) float32 [m]; 0 = no data.
        intrinsics: Shared intrinsics of both images (depth is aligned to colour).
        T_base_camera: Camera pose (4, 4) in the robot base frame at capture time.
    """

    rgb: NDArray[np.uint8]
    depth_m: NDArray[np.float32]
    intrinsics: CameraIntrinsics
    T_base_camera: NDArray[np.float64]


@dataclass(frozen=True)
class LaserReading:
    """Readings of the laser distance sensors on the tool.

    Attributes:
        distances_m: Range along each beam (L,) [m]; NaN where the sensor returned nothing.
        points_tcp: Hit points (L, 3) in the tcp frame [m]; NaN rows where no return.
    """

    distances_m: NDArray[np.float64]
    points_tcp: NDArray[np.float64]

    @property
    def valid(self) -> NDArray[np.bool_]:
        """(L,) True where the beam returned a distance."""
        return np.isfinite(self.distances_m)


@dataclass(frozen=True)
class AScan:
    """One ultrasonic A-scan.

    Attributes:
        samples: Received amplitude (S,) float, arbitrary units, time-ordered.
        sample_rate_hz: Sampling rate [Hz]; sample i is at t = i / sample_rate_hz after firing.
        frequency_hz: Probe centre frequency [Hz].
        T_base_tcp: Probe pose (4, 4) when fired.
    """

    samples: NDArray[np.float64]
    sample_rate_hz: float
    frequency_hz: float
    T_base_tcp: NDArray[np.float64]


@dataclass(frozen=True)
class TapRecord:
    """Force and microphone histories of one tap.

    Attributes:
        t_s: Sample times (S,) [s] from first contact.
        force_n: Contact force (S,) [N].
        sound: Microphone signal (S,) [Pa, arbitrary scale].
        T_base_tcp: Tapper pose (4, 4) at impact.
    """

    t_s: NDArray[np.float64]
    force_n: NDArray[np.float64]
    sound: NDArray[np.float64]
    T_base_tcp: NDArray[np.float64]


@dataclass(frozen=True)
class RobotState:
    """Robot telemetry of one control cycle.

    Attributes:
        t_s: Controller time [s].
        q: Joint positions (6,) [rad].
        qd: Joint velocities (6,) [rad/s].
        T_base_tcp: Tool centre point pose (4, 4).
        wrench_tcp: Contact wrench (6,) on the tool [N, N·m] in the tcp frame, (Fx, Fy, Fz, Tx, Ty, Tz).
    """

    t_s: float
    q: NDArray[np.float64]
    qd: NDArray[np.float64]
    T_base_tcp: NDArray[np.float64]
    wrench_tcp: NDArray[np.float64]


@runtime_checkable
class Camera(Protocol):
    """An RGB-D camera on the tool."""

    @property
    def intrinsics(self) -> CameraIntrinsics: ...

    def capture(self) -> RGBDFrame:
        """Take one aligned RGB-D frame at the current pose."""
        ...


@runtime_checkable
class LaserArray(Protocol):
    """The laser distance sensors around the probe."""

    def read(self) -> LaserReading: ...


@runtime_checkable
class ForceTorqueSensor(Protocol):
    """The flange force/torque sensor."""

    def read_wrench(self) -> NDArray[np.float64]:
        """Wrench (6,) in the tcp frame [N, N·m]."""
        ...


@runtime_checkable
class UltrasonicProbe(Protocol):
    """A contact ultrasonic probe."""

    def fire(self) -> AScan: ...


@runtime_checkable
class TapTester(Protocol):
    """An instrumented tapping head with a microphone."""

    def tap(self) -> TapRecord: ...


@runtime_checkable
class Robot(Protocol):
    """A 6-axis arm commanded at its control rate (UR RTDE: 500 Hz).

    A command holds until replaced; :meth:`sync` waits one control period (a
    simulator advances its physics by that period) and returns the new state.
    """

    @property
    def control_period_s(self) -> float: ...

    def state(self) -> RobotState: ...

    def command_joint_positions(self, q: NDArray[np.float64]) -> None:
        """Servo towards joint positions (6,) [rad]."""
        ...

    def command_joint_velocities(self, qd: NDArray[np.float64]) -> None:
        """Joint speeds (6,) [rad/s]."""
        ...

    def command_tcp_velocity(self, twist_base: NDArray[np.float64]) -> None:
        """Cartesian TCP twist (6,) (vx, vy, vz, wx, wy, wz) in the base frame [m/s, rad/s]."""
        ...

    def stop(self) -> None:
        """Decelerate to rest (protective stop)."""
        ...

    def sync(self) -> RobotState:
        """Wait one control period and return the new state."""
        ...
