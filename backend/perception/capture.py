"""The capture format (docs/capture-format.md): ``rgb.png``, ``depth.png``, ``camera.json``.

The same format comes from the simulator and from a real camera upload, so it is
validated strictly here, at the boundary: a truncated PNG, a depth image of the
wrong dtype or size, non-positive intrinsics or a non-rigid pose are rejected
with an error naming the field.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import ValidationError

from backend.core.errors import InvalidInputError
from backend.formats import CameraDocument, first_error
from backend.hardware import CameraIntrinsics

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
MAX_IMAGE_PIXELS = 40_000_000
"""Most pixels a capture image may have (a 4K colour image has 8.3 million), checked on the
PNG header before anything is decoded."""
CAPTURE_FILES = ("rgb.png", "depth.png", "camera.json")


class CaptureError(InvalidInputError):
    """A capture is malformed; ``field`` names the file or key that is wrong."""


@dataclass(frozen=True)
class Capture:
    """One validated RGB-D capture.

    Attributes:
        rgb: (H, W, 3) uint8 colour image.
        depth_m: (H, W) float32 depth along the optical axis [m]; 0 where no data.
        intrinsics: Camera matrix and image size.
        depth_scale: Metres per unit of the stored 16-bit depth.
        T_base_camera: (4, 4) camera pose in the robot base frame.
        T_base_flange: (4, 4) flange pose at capture, if known.
        joint_positions: (6,) robot configuration at capture [rad], if known.
        meta: The remaining ``camera.json`` keys (scene, station, ...).
        joint_path_to_capture: (M, 6) configurations [rad] the robot moved through, in
            order, to reach ``joint_positions`` (the last row); the volume it swept along
            this joint-space polyline is known to be free. None if not given.
    """

    rgb: NDArray[np.uint8]
    depth_m: NDArray[np.float32]
    intrinsics: CameraIntrinsics
    depth_scale: float
    T_base_camera: NDArray[np.float64]
    T_base_flange: NDArray[np.float64] | None
    joint_positions: NDArray[np.float64] | None
    meta: dict[str, Any]
    joint_path_to_capture: NDArray[np.float64] | None = None


def _decode_png(data: bytes, field: str) -> NDArray[Any]:
    from PIL import Image

    if not data.startswith(PNG_SIGNATURE):
        raise CaptureError(f"{field} is not a PNG file (bad signature)", field=field)
    try:
        with Image.open(io.BytesIO(data)) as img:
            width, height = img.size  # from the header: nothing decoded yet
            if width * height > MAX_IMAGE_PIXELS:
                raise CaptureError(
                    f"{field} is {width}x{height} px; at most {MAX_IMAGE_PIXELS:,} pixels "
                    "are accepted",
                    field=field,
                )
            img.load()  # forces a full decode: a truncated file raises here
            if img.mode in ("I;16", "I;16B", "I;16L"):
                return np.asarray(img, dtype=np.uint16)
            if img.mode == "I":
                return np.asarray(img, dtype=np.int32)
            return np.asarray(img)
    except (OSError, SyntaxError, ValueError, Image.DecompressionBombError) as exc:
        raise CaptureError(f"{field} could not be decoded: {exc}", field=field) from exc


def parse_camera_json(data: bytes | str | dict[str, Any]) -> CameraDocument:
    """Validate ``camera.json`` content."""
    try:
        obj = json.loads(data) if isinstance(data, bytes | str) else data
    except json.JSONDecodeError as exc:
        raise CaptureError(f"camera.json is not valid JSON: {exc}", field="camera.json") from exc
    try:
        return CameraDocument.model_validate(obj)
    except ValidationError as exc:
        loc, msg = first_error(exc)
        raise CaptureError(f"camera.json.{loc}: {msg}", field=f"camera.json.{loc}") from exc


def parse_capture(
    *, rgb_png: bytes, depth_png: bytes, camera_json: bytes | str | dict[str, Any]
) -> Capture:
    """Decode and validate the three files of a capture.

    Raises:
        CaptureError: naming the file or key that is wrong.
    """
    cam = parse_camera_json(camera_json)
    rgb = _decode_png(rgb_png, "rgb.png")
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] not in (3, 4):
        raise CaptureError(
            f"rgb.png must be 8-bit RGB, got dtype {rgb.dtype} shape {rgb.shape}", field="rgb.png"
        )
    rgb = np.ascontiguousarray(rgb[..., :3])
    depth = _decode_png(depth_png, "depth.png")
    if depth.ndim != 2 or depth.dtype not in (np.uint16, np.int32):
        raise CaptureError(
            f"depth.png must be single-channel 16-bit, got dtype {depth.dtype} shape {depth.shape}",
            field="depth.png",
        )
    if depth.dtype == np.int32 and (depth.min() < 0 or depth.max() > 65535):
        raise CaptureError("depth.png values must fit in 16 bits", field="depth.png")
    size = (cam.height, cam.width)
    for name, img in (("rgb.png", rgb), ("depth.png", depth)):
        if img.shape[:2] != size:
            raise CaptureError(
                f"{name} is {img.shape[1]}x{img.shape[0]} px but camera.json says "
                f"{cam.width}x{cam.height}",
                field=name,
            )
    K = np.asarray(cam.K, dtype=np.float64)
    if not (0 <= K[0, 2] <= cam.width and 0 <= K[1, 2] <= cam.height):
        raise CaptureError(
            "camera.json.K: principal point lies outside the image", field="camera.json.K"
        )
    extra = cam.model_dump(
        exclude={
            "width",
            "height",
            "K",
            "depth_scale",
            "T_base_camera",
            "T_base_flange",
            "joint_positions",
            "joint_path_to_capture",
        }
    )
    return Capture(
        rgb=rgb,
        depth_m=(depth.astype(np.float32) * np.float32(cam.depth_scale)),
        intrinsics=CameraIntrinsics(width=cam.width, height=cam.height, K=K),
        depth_scale=cam.depth_scale,
        T_base_camera=np.asarray(cam.T_base_camera, dtype=np.float64),
        T_base_flange=None if cam.T_base_flange is None else np.asarray(cam.T_base_flange),
        joint_positions=None if cam.joint_positions is None else np.asarray(cam.joint_positions),
        meta=extra,
        joint_path_to_capture=(
            None
            if cam.joint_path_to_capture is None
            else np.asarray(cam.joint_path_to_capture, dtype=np.float64).reshape(-1, 6)
        ),
    )


def load_capture(directory: str | Path) -> Capture:
    """Read a capture directory (``rgb.png``, ``depth.png``, ``camera.json``)."""
    d = Path(directory)
    for name in CAPTURE_FILES:
        if not (d / name).is_file():
            raise CaptureError(f"capture directory {d} has no {name}", field=name)
    return parse_capture(
        rgb_png=(d / "rgb.png").read_bytes(),
        depth_png=(d / "depth.png").read_bytes(),
        camera_json=(d / "camera.json").read_bytes(),
    )
