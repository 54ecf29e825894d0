"""The RealSense adapter's conversions and pose interpolation (``backend.hardware.realsense``).

Without a camera: the pure functions between the SDK's values and the project's, against
exact ground truth, and the device search's error where no camera is connected.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from backend.core.transforms import matrix_from_quat_wxyz, quat_wxyz_from_matrix, so3_exp
from backend.formats.recording import RecordingError
from backend.formats.recording_import import depth_units, write_rgbd_capture
from backend.hardware import CameraIntrinsics
from backend.hardware.realsense import (
    PoseHistory,
    RealSenseCamera,
    RealSenseError,
    camera_pose_at,
    frame_from_arrays,
    intrinsics_from_sdk,
)
from backend.perception import load_capture
from backend.robot import load_tool_calibration

# a D415's colour stream at 1280 x 720 (values as rs-enumerate-devices -c prints them)
D415: dict[str, Any] = {
    "width": 1280,
    "height": 720,
    "fx": 909.7869873046875,
    "fy": 908.8516845703125,
    "ppx": 644.6580200195312,
    "ppy": 366.5118103027344,
    "model": "distortion.inverse_brown_conrady",
    "coeffs": [0.0, 0.0, 0.0, 0.0, 0.0],
}


def test_intrinsics_from_the_sdk() -> None:
    intr, dist = intrinsics_from_sdk(**D415)
    K = np.array([[D415["fx"], 0, D415["ppx"]], [0, D415["fy"], D415["ppy"]], [0, 0, 1]])
    np.testing.assert_array_equal(intr.K, K)
    assert (intr.width, intr.height) == (1280, 720)
    assert dist.model == "inverse_brown_conrady" and dist.coeffs == (0.0,) * 5 and dist.is_zero
    _, bc = intrinsics_from_sdk(
        **{**D415, "model": "brown_conrady", "coeffs": [0.1, -0.2, 0, 0, 0]}
    )
    assert bc.coeffs == (0.1, -0.2, 0.0, 0.0, 0.0) and not bc.is_zero
    with pytest.raises(RealSenseError, match="unknown distortion model 'fisheye9'"):
        intrinsics_from_sdk(**{**D415, "model": "fisheye9"})
    with pytest.raises(RealSenseError, match="focal lengths must be finite and > 0"):
        intrinsics_from_sdk(**{**D415, "fx": 0.0})
    with pytest.raises(RealSenseError, match="image size must be positive"):
        intrinsics_from_sdk(**{**D415, "width": 0})


def _arrays(rng: np.random.Generator, h: int = 48, w: int = 64) -> tuple[np.ndarray, np.ndarray]:
    color = rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8)
    raw = rng.integers(0, 65536, size=(h, w), dtype=np.uint16)
    raw[rng.random((h, w)) < 0.1] = 0  # no data
    return color, raw


@pytest.mark.parametrize("seed", range(4))
def test_frame_from_arrays_rescales_depth_and_orders_channels(seed: int) -> None:
    rng = np.random.default_rng(seed)
    color, raw = _arrays(rng)
    intr = CameraIntrinsics(64, 48, np.array([[50.0, 0, 32], [0, 50.0, 24], [0, 0, 1]]))
    T = np.eye(4)
    T[:3, 3] = rng.normal(size=3)
    scale = [0.001, 0.0001, 0.0002, 0.0005][seed]  # D415 default, D405, and other units
    f = frame_from_arrays(color, raw, depth_scale=scale, intrinsics=intr, T_base_camera=T)
    np.testing.assert_array_equal(f.rgb, color)
    assert f.depth_m.dtype == np.float32
    np.testing.assert_array_equal(f.depth_m, (raw.astype(np.float64) * scale).astype(np.float32))
    np.testing.assert_array_equal(f.depth_m == 0, raw == 0)
    np.testing.assert_array_equal(f.T_base_camera, T)
    bgr = frame_from_arrays(
        color[:, :, ::-1],
        raw,
        depth_scale=scale,
        intrinsics=intr,
        T_base_camera=T,
        color_format="bgr8",
    )
    np.testing.assert_array_equal(bgr.rgb, color)
    # in the capture format's 0.1 mm units: a whole number of them per device unit
    in_range = raw.astype(np.float64) * scale <= 6.5535
    expect = np.where(in_range, np.rint(raw * (scale / 0.0001)), 0).astype(np.uint16)
    np.testing.assert_array_equal(depth_units(f.depth_m), expect)


def test_frame_from_arrays_refuses_what_is_not_one_aligned_frame() -> None:
    color, raw = _arrays(np.random.default_rng(9))
    intr = CameraIntrinsics(64, 48, np.eye(3))
    kw: dict[str, Any] = {"intrinsics": intr, "T_base_camera": np.eye(4)}
    with pytest.raises(RealSenseError, match="is depth aligned to colour"):
        frame_from_arrays(color, raw[:, :32], depth_scale=0.001, **kw)
    with pytest.raises(RealSenseError, match=r"depth must be .* uint16"):
        frame_from_arrays(color, raw.astype(np.float32), depth_scale=0.001, **kw)
    with pytest.raises(RealSenseError, match="colour must be"):
        frame_from_arrays(color[:, :, 0], raw, depth_scale=0.001, **kw)
    with pytest.raises(RealSenseError, match="depth_scale must be > 0"):
        frame_from_arrays(color, raw, depth_scale=0.0, **kw)


def _screw(
    t: np.ndarray, R0: np.ndarray, w: np.ndarray, p0: np.ndarray, v: np.ndarray
) -> np.ndarray:
    """Poses of a constant angular velocity ``w`` and a constant velocity ``v`` at times t."""
    T = np.tile(np.eye(4), (len(t), 1, 1))
    T[:, :3, :3] = np.stack([R0 @ so3_exp(w * ti) for ti in t])
    T[:, :3, 3] = p0 + np.outer(t, v)
    return T


@pytest.mark.parametrize("seed", range(5))
def test_pose_history_is_exact_on_a_constant_screw_motion(seed: int) -> None:
    rng = np.random.default_rng(seed)
    R0 = so3_exp(rng.normal(size=3))
    w, p0, v = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3) * 0.2
    t = np.cumsum(rng.uniform(0.001, 0.004, size=50))  # an irregular 500 Hz-ish history
    history = PoseHistory(t, _screw(t, R0, w, p0, v))
    query = np.r_[t[0], t[-1], t[7], rng.uniform(t[0], t[-1], size=40)]
    truth = _screw(query, R0, w, p0, v)
    got = np.stack([history.pose_at(float(q)) for q in query])
    assert np.abs(got - truth).max() < 1e-12


def _slerp_wxyz(qa: np.ndarray, qb: np.ndarray, s: float) -> np.ndarray:
    if qa @ qb < 0:
        qb = -qb
    omega = float(np.arccos(np.clip(qa @ qb, -1.0, 1.0)))
    q: np.ndarray = (np.sin((1 - s) * omega) * qa + np.sin(s * omega) * qb) / np.sin(omega)
    return q


@pytest.mark.parametrize("seed", range(5))
def test_pose_history_interpolates_rotation_by_slerp_and_translation_linearly(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    T = np.tile(np.eye(4), (2, 1, 1))
    T[:, :3, :3] = [so3_exp(rng.normal(size=3)), so3_exp(rng.normal(size=3))]
    T[:, :3, 3] = rng.normal(size=(2, 3))
    history = PoseHistory(np.array([10.0, 10.5]), T)
    for s in rng.uniform(0, 1, size=10):
        got = history.pose_at(10.0 + 0.5 * s)
        q = _slerp_wxyz(quat_wxyz_from_matrix(T[0, :3, :3]), quat_wxyz_from_matrix(T[1, :3, :3]), s)
        np.testing.assert_allclose(got[:3, :3], matrix_from_quat_wxyz(q), atol=1e-12)
        np.testing.assert_allclose(got[:3, 3], (1 - s) * T[0, :3, 3] + s * T[1, :3, 3], atol=1e-12)


def test_camera_pose_at_uses_the_tool_calibration_mount_and_refuses_outside_times() -> None:
    rng = np.random.default_rng(7)
    t = np.array([0.0, 0.002, 0.004])
    T = _screw(t, so3_exp(rng.normal(size=3)), rng.normal(size=3), rng.normal(size=3), np.ones(3))
    mount = load_tool_calibration("cw_probe").T_flange_camera
    history = PoseHistory(t, T)
    np.testing.assert_allclose(camera_pose_at(history, 0.002, mount), T[1] @ mount, atol=1e-15)
    with pytest.raises(
        RealSenseError, match=r"frame time 0.005000 s lies outside .*0.000000, 0.004000"
    ):
        camera_pose_at(history, 0.005, mount)
    with pytest.raises(RealSenseError, match="strictly increasing"):
        PoseHistory(np.array([0.0, 0.0]), T[:2])
    with pytest.raises(RealSenseError, match=r"times .* and poses"):
        PoseHistory(t, T[:2])


def test_opening_without_a_camera_says_so() -> None:
    expect = (
        "no RealSense device found"
        if importlib.util.find_spec("pyrealsense2") is not None
        else "needs pyrealsense2"
    )
    with pytest.raises(RealSenseError, match=expect):
        RealSenseCamera(pose_at=lambda t: np.eye(4))


def test_a_live_frame_is_written_in_the_capture_format(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    color, raw = _arrays(rng)
    raw[raw > 6553] //= 10  # all within the format's 6.5535 m at the D415's 1 mm unit
    intr, dist = intrinsics_from_sdk(
        **{
            **D415,
            "width": 64,
            "height": 48,
            "ppx": 31.5,
            "ppy": 23.5,
            "coeffs": [0.01, -0.02, 0.0, 0.0, 0.003],
        }
    )
    T = np.eye(4)
    T[:3, :3] = so3_exp(rng.normal(size=3))
    T[:3, 3] = rng.normal(size=3)
    f = frame_from_arrays(color, raw, depth_scale=0.001, intrinsics=intr, T_base_camera=T)
    extra = {"distortion_model": dist.model, "distortion_coeffs": list(dist.coeffs)}
    out = write_rgbd_capture(tmp_path / "cap", f, extra=extra)
    got = load_capture(out)
    np.testing.assert_array_equal(got.rgb, color)
    np.testing.assert_array_equal(got.intrinsics.K, intr.K)
    np.testing.assert_array_equal(got.T_base_camera, T)
    assert got.meta["distortion_coeffs"] == [0.01, -0.02, 0.0, 0.0, 0.003]
    units = cv2.imread(str(out / "depth.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(units, raw.astype(np.uint32) * 10)  # 1 mm = 10 × 0.1 mm
    with pytest.raises(RecordingError, match="already exists"):
        write_rgbd_capture(tmp_path / "cap", f)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cap"]
