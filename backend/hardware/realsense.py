"""An Intel RealSense D415 on the tool: the :class:`~backend.hardware.Camera` on ``pyrealsense2``.

The SDK is imported only when a camera is opened, so the service and the tests run without
librealsense. What the SDK hands over is turned into project values by pure functions that
are tested without a camera:

- :func:`intrinsics_from_sdk`: ``rs2_intrinsics`` fields → :class:`CameraIntrinsics` and its
  :class:`Distortion` (model and coefficients, kept beside the pinhole ``K``);
- :func:`frame_from_arrays`: the colour image, the colour-aligned raw depth and the device's
  ``depth_scale`` [m per unit] → an :class:`RGBDFrame` with depth in metres;
- :class:`PoseHistory` and :func:`camera_pose_at`: ``T_base_camera`` at a frame's timestamp
  from the robot's time-stamped flange poses (translation linear, rotation slerp).

:class:`RealSenseCamera` does the SDK calls: it finds the device, streams colour and depth
(``rs.align`` maps depth onto the colour image, so both share the colour intrinsics) and
returns each frame with its timestamp.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from backend.core.arrays import F64
from backend.core.errors import HullscanError
from backend.core.transforms import so3_exp, so3_log

from ._protocols import CameraIntrinsics, RGBDFrame

DISTORTION_MODELS = (
    "none",
    "brown_conrady",
    "inverse_brown_conrady",
    "modified_brown_conrady",
    "ftheta",
    "kannala_brandt4",
    "plumb_bob",
    "rational_polynomial",
    "equidistant",
)
"""Distortion model names: librealsense's ``rs2_distortion`` and ROS ``CameraInfo``'s."""


class RealSenseError(HullscanError):
    """The camera, one of its streams or a frame's pose is not what the capture needs."""


@dataclass(frozen=True)
class Distortion:
    """Lens distortion of an image, as the camera reports it.

    Attributes:
        model: One of :data:`DISTORTION_MODELS` (``"none"``: a pinhole image).
        coeffs: The model's coefficients, e.g. Brown–Conrady ``(k1, k2, p1, p2, k3)``.
    """

    model: str
    coeffs: tuple[float, ...]

    @property
    def is_zero(self) -> bool:
        """True when the image is pinhole (no model, or all coefficients 0)."""
        return self.model == "none" or not any(self.coeffs)


@dataclass(frozen=True)
class RealSenseFrame:
    """One colour-aligned frame with what the capture format keeps beside it.

    Attributes:
        frame: Colour, depth [m], the colour intrinsics and ``T_base_camera``.
        distortion: Distortion of the colour image (the aligned depth shares it).
        timestamp_s: Capture time of the colour frame [s] in ``timestamp_domain``.
        timestamp_domain: librealsense's clock of the timestamp (``global_time`` is the
            host clock, the one a robot pose history is stamped with).
        depth_scale: The device's metres per raw depth unit.
    """

    frame: RGBDFrame
    distortion: Distortion
    timestamp_s: float
    timestamp_domain: str
    depth_scale: float


def intrinsics_from_sdk(
    *,
    width: int,
    height: int,
    fx: float,
    fy: float,
    ppx: float,
    ppy: float,
    model: str,
    coeffs: Sequence[float],
) -> tuple[CameraIntrinsics, Distortion]:
    """The project's intrinsics of librealsense's ``rs2_intrinsics`` fields.

    Args:
        width: Image width [px].
        height: Image height [px].
        fx: Focal length along x [px].
        fy: Focal length along y [px].
        ppx: Principal point x [px].
        ppy: Principal point y [px].
        model: Distortion model name (``str(rs.distortion.x)`` or its bare name).
        coeffs: Distortion coefficients (librealsense reports five).

    Raises:
        RealSenseError: A non-positive size or focal length, a non-finite value or an
            unknown distortion model.
    """
    name = model.split(".")[-1].lower()
    if name not in DISTORTION_MODELS:
        raise RealSenseError(
            f"unknown distortion model {model!r}; known: {', '.join(DISTORTION_MODELS)}",
            field="intrinsics.model",
        )
    if width <= 0 or height <= 0:
        raise RealSenseError(
            f"image size must be positive, got {width} x {height} px", field="intrinsics"
        )
    values = np.array([fx, fy, ppx, ppy, *coeffs], dtype=np.float64)
    if not np.all(np.isfinite(values)) or fx <= 0 or fy <= 0:
        raise RealSenseError(
            f"focal lengths must be finite and > 0 and the rest finite, got fx={fx}, fy={fy}, "
            f"ppx={ppx}, ppy={ppy}, coeffs={list(coeffs)}",
            field="intrinsics",
        )
    K = np.array([[fx, 0.0, ppx], [0.0, fy, ppy], [0.0, 0.0, 1.0]], dtype=np.float64)
    return (
        CameraIntrinsics(width=int(width), height=int(height), K=K),
        Distortion(model=name, coeffs=tuple(float(c) for c in coeffs)),
    )


def frame_from_arrays(
    color: ArrayLike,
    depth_raw: ArrayLike,
    *,
    depth_scale: float,
    intrinsics: CameraIntrinsics,
    T_base_camera: ArrayLike,
    color_format: Literal["rgb8", "bgr8"] = "rgb8",
) -> RGBDFrame:
    """An :class:`RGBDFrame` in project units from the SDK's arrays.

    Args:
        color: Colour image (H, W, 3) uint8 in ``color_format`` channel order.
        depth_raw: Depth aligned to the colour image (H, W) uint16 in device units; 0 = no data.
        depth_scale: The device's metres per depth unit (``get_depth_scale()``; D415: 0.001).
        intrinsics: The colour stream's intrinsics (the aligned depth shares them).
        T_base_camera: Camera pose (4, 4) in the robot base frame at the frame's time.
        color_format: Channel order of ``color``.

    Returns:
        The frame with RGB colour and depth [m] float32 (0 where the camera saw nothing).

    Raises:
        RealSenseError: Wrong dtypes or shapes, images of different sizes or not the
            intrinsics' size, or a depth scale that is not a positive number.
    """
    rgb = np.asarray(color)
    depth = np.asarray(depth_raw)
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise RealSenseError(
            f"colour must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}", field="color"
        )
    if depth.dtype != np.uint16 or depth.ndim != 2:
        raise RealSenseError(
            f"depth must be (H, W) uint16 device units, got {depth.shape} {depth.dtype}",
            field="depth",
        )
    size = (intrinsics.height, intrinsics.width)
    if rgb.shape[:2] != size or depth.shape != size:
        raise RealSenseError(
            f"colour {rgb.shape[1]} x {rgb.shape[0]} px and depth {depth.shape[1]} x "
            f"{depth.shape[0]} px must both be the intrinsics' {size[1]} x {size[0]} px "
            "(is depth aligned to colour?)",
            field="depth",
        )
    if not (np.isfinite(depth_scale) and depth_scale > 0):
        raise RealSenseError(
            f"depth_scale must be > 0 [m per unit], got {depth_scale}", field="depth_scale"
        )
    T = np.asarray(T_base_camera, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise RealSenseError("T_base_camera must be a finite 4 x 4 matrix", field="T_base_camera")
    if color_format == "bgr8":
        rgb = rgb[:, :, ::-1]
    depth_m = (depth.astype(np.float64) * depth_scale).astype(np.float32)
    return RGBDFrame(
        rgb=np.ascontiguousarray(rgb),
        depth_m=depth_m,
        intrinsics=intrinsics,
        T_base_camera=T,
    )


@dataclass(frozen=True)
class PoseHistory:
    """Time-stamped poses of one frame (e.g. the robot's ``T_base_flange`` at 500 Hz).

    Attributes:
        t_s: Strictly increasing sample times (N,) [s], N ≥ 1, on the camera's clock.
        T: Rigid poses (N, 4, 4) at those times.
    """

    t_s: F64
    T: F64

    def __post_init__(self) -> None:
        t = np.asarray(self.t_s, dtype=np.float64)
        T = np.asarray(self.T, dtype=np.float64)
        if t.ndim != 1 or len(t) < 1 or T.shape != (len(t), 4, 4):
            raise RealSenseError(
                f"a pose history needs times (N,) and poses (N, 4, 4), N >= 1; got {t.shape} "
                f"and {T.shape}",
                field="pose_history",
            )
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(T))):
            raise RealSenseError("a pose history must be finite", field="pose_history")
        if np.any(np.diff(t) <= 0):
            raise RealSenseError(
                "pose history times must be strictly increasing", field="pose_history.t_s"
            )
        R = T[:, :3, :3]
        if np.abs(R.transpose(0, 2, 1) @ R - np.eye(3)).max() > 1e-6:
            raise RealSenseError(
                "pose history rotations must be orthonormal", field="pose_history.T"
            )
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "T", T)

    def pose_at(self, t_s: float) -> F64:
        """The pose (4, 4) at ``t_s`` [s]: translation linear, rotation slerp between samples.

        Raises:
            RealSenseError: ``t_s`` lies outside ``[t_s[0], t_s[-1]]``.
        """
        t = self.t_s
        if not (t[0] <= t_s <= t[-1]):
            raise RealSenseError(
                f"frame time {t_s:.6f} s lies outside the robot pose history "
                f"[{t[0]:.6f}, {t[-1]:.6f}] s; record the robot's poses over the capture "
                "and stamp both on one clock",
                field="timestamp_s",
            )
        i = int(np.clip(np.searchsorted(t, t_s, side="right") - 1, 0, len(t) - 1))
        if i == len(t) - 1:
            return np.array(self.T[i], dtype=np.float64)
        s = (t_s - t[i]) / (t[i + 1] - t[i])
        A, B = self.T[i], self.T[i + 1]
        out = np.eye(4)
        # slerp of unit quaternions == the geodesic on SO(3): R_a · exp(s · log(R_aᵀ R_b))
        out[:3, :3] = A[:3, :3] @ so3_exp(s * so3_log(A[:3, :3].T @ B[:3, :3]))
        out[:3, 3] = (1.0 - s) * A[:3, 3] + s * B[:3, 3]
        return out


def camera_pose_at(history: PoseHistory, t_s: float, T_flange_camera: ArrayLike) -> F64:
    """``T_base_camera`` (4, 4) at ``t_s`` [s] from a flange pose history.

    ``T_base_camera = T_base_flange(t_s) · T_flange_camera`` with the flange pose
    interpolated (:meth:`PoseHistory.pose_at`) and ``T_flange_camera`` from the tool
    calibration's camera mount.

    Raises:
        RealSenseError: ``t_s`` lies outside the history.
    """
    return history.pose_at(t_s) @ np.asarray(T_flange_camera, dtype=np.float64)


class RealSenseCamera:
    """A D415 streaming colour and colour-aligned depth (the :class:`Camera` Protocol).

    Args:
        pose_at: ``T_base_camera`` (4, 4) at a frame time [s] (e.g.
            ``lambda t: camera_pose_at(history, t, tool.T_flange_camera)``).
        serial: The device's serial number; None: the only connected device.
        width: Stream width [px] (D415: 1280).
        height: Stream height [px] (D415: 720).
        fps: Frame rate [Hz].
        playback: A recording (``.db3``, or ``.bag`` of older SDKs) to replay instead of a
            device; its streams are aligned the same way.
        timeout_s: Longest wait for a frame [s].

    Raises:
        RealSenseError: ``pyrealsense2`` is not installed, no (or not this) device is
            connected, or the device does not deliver both streams.
    """

    def __init__(
        self,
        *,
        pose_at: Callable[[float], F64],
        serial: str | None = None,
        width: int = 1280,
        height: int = 720,
        fps: int = 30,
        playback: str | Path | None = None,
        timeout_s: float = 5.0,
    ) -> None:
        try:
            import pyrealsense2 as rs
        except ImportError:
            raise RealSenseError(
                "the RealSense camera needs pyrealsense2 (pip install pyrealsense2)",
                field="camera",
            ) from None
        self._rs: Any = rs
        self._pose_at = pose_at
        self._timeout_ms = int(timeout_s * 1000)
        config = rs.config()
        if playback is not None:
            if not Path(playback).exists():
                raise RealSenseError(f"no recording at {str(playback)!r}", field="playback")
            config.enable_device_from_file(str(playback), repeat_playback=False)
        else:
            config.enable_device(_find_device(rs, serial))
            config.enable_stream(rs.stream.color, width, height, rs.format.rgb8, fps)
            config.enable_stream(rs.stream.depth, width, height, rs.format.z16, fps)
        self._pipeline = rs.pipeline()
        try:
            profile = self._pipeline.start(config)
        except RuntimeError as exc:
            raise RealSenseError(
                f"the camera cannot stream colour {width} x {height} rgb8 and depth z16 at "
                f"{fps} Hz: {exc}",
                field="camera",
            ) from None
        kinds = {str(s.stream_type()).split(".")[-1] for s in profile.get_streams()}
        missing = sorted({"color", "depth"} - kinds)
        if missing:
            self._pipeline.stop()
            raise RealSenseError(
                f"stream missing: {', '.join(missing)} (the device streams {sorted(kinds)})",
                field="camera",
            )
        self.depth_scale = float(profile.get_device().first_depth_sensor().get_depth_scale())
        self._align = rs.align(rs.stream.color)
        color = profile.get_stream(rs.stream.color).as_video_stream_profile().get_intrinsics()
        self._intrinsics, self.distortion = _sdk_intrinsics(color)

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """The colour stream's intrinsics (shared by the aligned depth)."""
        return self._intrinsics

    def capture(self) -> RGBDFrame:
        """Take one aligned RGB-D frame (its pose from ``pose_at`` at the frame's time)."""
        return self.capture_frame().frame

    def capture_frame(self) -> RealSenseFrame:
        """One aligned frame with its distortion, timestamp and the device's depth scale.

        Raises:
            RealSenseError: No frame within the timeout, a stream missing from the frame set,
                or the frame time outside what ``pose_at`` knows.
        """
        try:
            frames = self._pipeline.wait_for_frames(self._timeout_ms)
        except RuntimeError as exc:
            raise RealSenseError(
                f"no frame within {self._timeout_ms} ms: {exc}", field="camera"
            ) from None
        aligned = self._align.process(frames)
        color, depth = aligned.get_color_frame(), aligned.get_depth_frame()
        missing = [name for name, f in (("color", color), ("depth", depth)) if not f]
        if missing:
            raise RealSenseError(
                f"stream missing from the frame set: {', '.join(missing)}", field="camera"
            )
        fmt = str(color.profile.format()).split(".")[-1]  # a recording keeps its own format
        if fmt not in ("rgb8", "bgr8"):
            raise RealSenseError(
                f"colour format {fmt!r} is not supported; supported: rgb8, bgr8", field="camera"
            )
        intr, dist = _sdk_intrinsics(color.profile.as_video_stream_profile().get_intrinsics())
        t_s = float(color.get_timestamp()) / 1000.0  # librealsense stamps in ms
        frame = frame_from_arrays(
            np.asanyarray(color.get_data()),
            np.asanyarray(depth.get_data()),
            depth_scale=self.depth_scale,
            intrinsics=intr,
            T_base_camera=self._pose_at(t_s),
            color_format="rgb8" if fmt == "rgb8" else "bgr8",
        )
        domain = str(color.get_frame_timestamp_domain()).split(".")[-1]
        return RealSenseFrame(frame, dist, t_s, domain, self.depth_scale)

    def close(self) -> None:
        """Stop streaming."""
        self._pipeline.stop()


def _sdk_intrinsics(i: Any) -> tuple[CameraIntrinsics, Distortion]:
    return intrinsics_from_sdk(
        width=int(i.width),
        height=int(i.height),
        fx=float(i.fx),
        fy=float(i.fy),
        ppx=float(i.ppx),
        ppy=float(i.ppy),
        model=str(i.model),
        coeffs=[float(c) for c in i.coeffs],
    )


def _find_device(rs: Any, serial: str | None) -> str:
    """The serial number of the device to open (the only one, or ``serial``)."""
    devices = rs.context().query_devices()
    serials = [d.get_info(rs.camera_info.serial_number) for d in devices]
    if not serials:
        raise RealSenseError(
            "no RealSense device found: connect the D415 to a USB 3 port "
            "(rs-enumerate-devices lists what librealsense sees)",
            field="camera",
        )
    if serial is None:
        if len(serials) > 1:
            raise RealSenseError(
                f"{len(serials)} RealSense devices are connected ({', '.join(serials)}); "
                "name one by its serial number",
                field="camera.serial",
            )
        return str(serials[0])
    if serial not in serials:
        raise RealSenseError(
            f"no RealSense device with serial {serial!r}; connected: {', '.join(serials)}",
            field="camera.serial",
        )
    return serial
