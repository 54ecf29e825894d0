"""A ROS 2 recording and the robot's pose → a capture folder (docs/capture-format.md).

The frame comes from :func:`backend.formats.recording.read_recording`; the camera pose
either directly (a 4 × 4 ``T_base_camera``) or from the robot's configuration as the
simulated capture computes it: ``T_base_camera = fk(q) · T_flange_camera`` with the UR10e's
forward kinematics and the tool calibration's camera mount. The folder is written under a
temporary name beside ``out_dir`` and renamed when complete, so a failed import leaves
nothing behind.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from backend.core.arrays import F64
from backend.hardware import CameraIntrinsics, RGBDFrame
from backend.robot import UR10E, ToolCalibrationError, fk, load_tool_calibration

from ._document import first_error
from .camera import CameraDocument
from .recording import MAX_SKEW_S, RecordedFrame, RecordingError, RecordingTopics, read_recording

DEPTH_SCALE = 0.0001
"""Metres per unit of the written ``depth.png`` (the capture format's 100 µm unit)."""


@dataclass(frozen=True)
class RobotPose:
    """Where the camera was: the robot's configuration, or the camera pose itself.

    Attributes:
        joint_positions: UR10e configuration (6,) [rad]; None when only the pose is known.
        T_base_camera: Camera pose (4, 4) in the base frame; None when it follows from
            ``joint_positions`` and the tool calibration.
        joint_path_to_capture: Configurations (M, 6) [rad] the robot moved through to
            ``joint_positions`` (its last row), if recorded.
    """

    joint_positions: F64 | None = None
    T_base_camera: F64 | None = None
    joint_path_to_capture: F64 | None = None


def parse_robot_pose(text: str | bytes) -> RobotPose:
    """A robot pose from JSON.

    Accepted: a list of 6 joint angles [rad]; a 4 × 4 ``T_base_camera``; or an object with
    either ``joint_positions`` (and optionally ``joint_path_to_capture``) or
    ``T_base_camera``.

    Raises:
        RecordingError: Not JSON, or none of these forms (the message says which are).
    """
    forms = (
        "a list of 6 joint angles [rad], a 4 x 4 T_base_camera, or an object with "
        "joint_positions (and joint_path_to_capture) or T_base_camera"
    )
    try:
        doc = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise RecordingError(f"robot pose is not JSON: {exc}", field="robot_pose") from None
    if isinstance(doc, list):
        doc = {"T_base_camera": doc} if len(doc) == 4 else {"joint_positions": doc}
    if not isinstance(doc, dict) or not ({"joint_positions", "T_base_camera"} & doc.keys()):
        raise RecordingError(f"robot pose must be {forms}", field="robot_pose")
    extra = doc.keys() - {"joint_positions", "T_base_camera", "joint_path_to_capture"}
    if extra or ("joint_positions" in doc) == ("T_base_camera" in doc):
        raise RecordingError(
            f"robot pose must be {forms}, not both and nothing else", field="robot_pose"
        )
    try:
        out = RobotPose(**{k: np.asarray(v, dtype=np.float64) for k, v in doc.items()})
    except (TypeError, ValueError):
        raise RecordingError(f"robot pose must be {forms} (numbers)", field="robot_pose") from None
    q = out.joint_positions
    if q is not None:
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise RecordingError(
                f"robot pose joint_positions must be 6 finite angles [rad], got shape {q.shape}",
                field="robot_pose.joint_positions",
            )
        bad = np.flatnonzero((q < UR10E.q_min) | (q > UR10E.q_max))
        if len(bad):
            j = int(bad[0])
            raise RecordingError(
                f"robot pose: {UR10E.joint_names[j]} = {q[j]:.6g} rad lies outside its range "
                f"[{UR10E.q_min[j]:.6g}, {UR10E.q_max[j]:.6g}] rad",
                field="robot_pose.joint_positions",
            )
    return out


def camera_pose(pose: RobotPose, *, tool: str | Path = "cw_probe") -> tuple[F64, F64 | None]:
    """``(T_base_camera, T_base_flange)`` of a robot pose (the flange pose None if unknown).

    With joints: ``T_base_flange = fk(q)`` and ``T_base_camera = T_base_flange ·
    T_flange_camera`` (the tool calibration's camera mount), as the simulated capture does.

    Raises:
        RecordingError: The tool calibration cannot be loaded.
    """
    if pose.joint_positions is None:
        assert pose.T_base_camera is not None
        return pose.T_base_camera, None
    try:
        cal = load_tool_calibration(tool)
    except ToolCalibrationError as exc:
        raise RecordingError(f"tool {str(tool)!r}: {exc}", field="tool") from None
    T_base_flange = fk(pose.joint_positions)[0]
    return T_base_flange @ cal.T_flange_camera, T_base_flange


def camera_document(
    frame: RecordedFrame, pose: RobotPose, *, tool: str | Path = "cw_probe", source: str = ""
) -> CameraDocument:
    """The validated ``camera.json`` of a recorded frame at a robot pose.

    Keys beyond the format's: ``source`` (the recording's name), ``recording_time_s``,
    ``stamp_s``, ``topics``, ``distortion_model`` and ``distortion_coeffs`` (the image is
    used as pinhole ``K``; the distortion is kept for the record).

    Raises:
        RecordingError: The pose or the intrinsics make no valid ``camera.json``.
    """
    T_base_camera, T_base_flange = camera_pose(pose, tool=tool)
    extra = {
        "source": source,
        "recording_time_s": frame.time_s,
        "stamp_s": frame.stamp_s,
        "topics": list(frame.topics),
        "distortion_model": frame.distortion_model,
        "distortion_coeffs": list(frame.distortion_coeffs),
    }
    return _document(
        frame.intrinsics,
        T_base_camera,
        T_base_flange=T_base_flange,
        joint_positions=pose.joint_positions if T_base_flange is not None else None,
        joint_path_to_capture=pose.joint_path_to_capture,
        extra=extra,
    )


def _document(
    intrinsics: CameraIntrinsics,
    T_base_camera: F64,
    *,
    T_base_flange: F64 | None,
    joint_positions: F64 | None,
    joint_path_to_capture: F64 | None,
    extra: Mapping[str, Any],
) -> CameraDocument:
    meta: dict[str, Any] = {
        "width": intrinsics.width,
        "height": intrinsics.height,
        "K": np.asarray(intrinsics.K).tolist(),
        "depth_scale": DEPTH_SCALE,
        "T_base_camera": np.asarray(T_base_camera).tolist(),
        **extra,
    }
    if T_base_flange is not None:
        meta["T_base_flange"] = np.asarray(T_base_flange).tolist()
    if joint_positions is not None:
        meta["joint_positions"] = np.asarray(joint_positions).tolist()
    if joint_path_to_capture is not None:
        meta["joint_path_to_capture"] = np.asarray(joint_path_to_capture).tolist()
    try:
        return CameraDocument.model_validate(meta)
    except ValidationError as exc:
        where, msg = first_error(exc)
        raise RecordingError(f"camera.json.{where}: {msg}", field=f"camera.json.{where}") from None


def write_rgbd_capture(
    out_dir: str | Path,
    frame: RGBDFrame,
    *,
    joint_positions: F64 | None = None,
    T_base_flange: F64 | None = None,
    joint_path_to_capture: F64 | None = None,
    extra: Mapping[str, Any] | None = None,
) -> Path:
    """Write a camera's frame (e.g. a live RealSense frame) as a capture folder, atomically.

    Args:
        out_dir: The capture folder to create; must not exist.
        frame: Colour, depth [m], intrinsics and ``T_base_camera``.
        joint_positions: The robot configuration (6,) [rad] at the frame, if known.
        T_base_flange: The flange pose (4, 4) at the frame, if known.
        joint_path_to_capture: Configurations (M, 6) [rad] the robot took to it, if known.
        extra: More ``camera.json`` keys (``distortion_model``, ``stamp_s``, ...).

    Raises:
        RecordingError: The frame makes no valid capture, or ``out_dir`` exists.
    """
    camera = _document(
        frame.intrinsics,
        frame.T_base_camera,
        T_base_flange=T_base_flange,
        joint_positions=joint_positions,
        joint_path_to_capture=joint_path_to_capture,
        extra=dict(extra or {}),
    )
    return write_capture_dir(out_dir, frame.rgb, frame.depth_m, camera)


def depth_units(depth_m: np.ndarray) -> np.ndarray:
    """Depth [m] as the capture format's uint16 units; beyond 6.5535 m becomes 0 (no data)."""
    units = np.rint(np.asarray(depth_m, dtype=np.float64) / DEPTH_SCALE)
    units[~np.isfinite(units) | (units < 0) | (units > 65535)] = 0
    return units.astype(np.uint16)


def write_capture_dir(
    out_dir: str | Path, rgb: np.ndarray, depth_m: np.ndarray, camera: CameraDocument
) -> Path:
    """Write ``rgb.png``, ``depth.png`` and ``camera.json`` atomically into a new folder.

    The files go into a temporary folder beside ``out_dir`` that is renamed to ``out_dir``
    when complete; on any error it is removed.

    Raises:
        RecordingError: ``out_dir`` exists, or a PNG cannot be encoded.
    """
    import cv2

    out = Path(out_dir)
    if out.exists():
        raise RecordingError(f"output {str(out)!r} already exists", field="out")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    try:
        ok_rgb, rgb_png = cv2.imencode(".png", np.ascontiguousarray(rgb[:, :, ::-1]))
        ok_depth, depth_png = cv2.imencode(".png", depth_units(depth_m))
        if not (ok_rgb and ok_depth):
            raise RecordingError("cannot encode the images as PNG", field="out")
        (tmp / "rgb.png").write_bytes(rgb_png.tobytes())
        (tmp / "depth.png").write_bytes(depth_png.tobytes())
        (tmp / "camera.json").write_text(
            json.dumps(camera.model_dump(mode="json", exclude_none=True), indent=2)
        )
        if out.exists():  # created meanwhile: never replace it
            raise RecordingError(f"output {str(out)!r} already exists", field="out")
        os.rename(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def import_recording(
    recording: str | Path,
    pose: RobotPose,
    out_dir: str | Path,
    *,
    tool: str | Path = "cw_probe",
    time_s: float | None = None,
    topics: RecordingTopics = RecordingTopics(),
    max_skew_s: float = MAX_SKEW_S,
) -> Path:
    """Import one frame of a ROS 2 recording as a capture folder.

    Args:
        recording: The ``.db3`` file (or rosbag2 folder).
        pose: Where the robot (camera) was during the frame (:func:`parse_robot_pose`).
        out_dir: The capture folder to create; must not exist.
        tool: Tool calibration whose camera mount places the camera on the flange.
        time_s: Seconds from the recording's start of the frame; None: the first
            complete colour + depth pair.
        topics: Topics to read (:class:`~backend.formats.recording.RecordingTopics`).
        max_skew_s: Largest colour–depth stamp difference of a pair [s].

    Returns:
        ``out_dir``.

    Raises:
        RecordingError: The recording, pose or output is not usable (names which); nothing
            is written then.
    """
    out = Path(out_dir)
    if out.exists():  # before reading a long recording
        raise RecordingError(f"output {str(out)!r} already exists", field="out")
    frame = read_recording(recording, time_s=time_s, topics=topics, max_skew_s=max_skew_s)
    camera = camera_document(frame, pose, tool=tool, source=Path(recording).name)
    return write_capture_dir(out, frame.rgb, frame.depth_m, camera)
