"""Code poses from one capture against exact ground truth (random poses at 0.5 m)."""

from __future__ import annotations

import numpy as np
import pytest

from backend.stitching import MarkerPoseError, pose_plane, pose_pnp
from sim.marker_images import code_plane_view

W, H = 1280, 720
K = np.array([[910.0, 0.0, 640.0], [0.0, 910.0, 360.0], [0.0, 0.0, 1.0]])  # D415 colour
SIZE_M = 0.16


def _case(rng: np.random.Generator, **kw: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    view = code_plane_view(rng, K, SIZE_M, width=W, height=H, **kw)
    return view.T_camera_marker, view.corners_px, view.depth_m


def _error(T_est: np.ndarray, T: np.ndarray) -> tuple[float, float]:
    """Position [mm] and rotation [mrad] error."""
    dR = T_est[:3, :3] @ T[:3, :3].T
    angle = np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1))
    return float(np.linalg.norm(T_est[:3, 3] - T[:3, 3]) * 1e3), float(angle * 1e3)


def test_exact_input_gives_the_exact_pose() -> None:
    rng = np.random.default_rng(1)
    for _ in range(5):
        T, uv, depth = _case(rng, corner_px=0.0, depth_noise_m=0.0, depth_bias=0.0)
        for est in (pose_pnp(uv, K, SIZE_M), pose_plane(uv, depth, K, SIZE_M)):
            dt, dr = _error(est.T_camera_marker, T)
            assert dt < 1e-4 and dr < 1e-3, (est.method, dt, dr)
            assert est.reprojection_px < 1e-6


def test_plane_method_beats_pnp_under_realistic_errors() -> None:
    rng = np.random.default_rng(7)
    errors: dict[str, list[tuple[float, float]]] = {"pnp": [], "plane": []}
    for _ in range(40):
        T, uv, depth = _case(rng)
        errors["pnp"].append(_error(pose_pnp(uv, K, SIZE_M).T_camera_marker, T))
        errors["plane"].append(_error(pose_plane(uv, depth, K, SIZE_M).T_camera_marker, T))
    pnp, plane = (np.array(errors[k]) for k in ("pnp", "plane"))
    # measured (seed 7): plane p50 0.12 mm / 0.32 mrad, p95 0.37 mm / 0.66 mrad; PnP p50
    # 0.18 mm / 2.5 mrad, p95 0.33 mm / 18.7 mrad: the depth plane fixes the tilt that
    # four corners pin down poorly
    assert np.median(plane[:, 0]) < 0.2 and np.percentile(plane[:, 0], 95) < 0.5
    assert np.median(plane[:, 1]) < 0.4 and np.percentile(plane[:, 1], 95) < 1.0
    assert np.median(pnp[:, 1]) > 4 * np.median(plane[:, 1])


def test_bad_input_is_named() -> None:
    rng = np.random.default_rng(3)
    _, uv, depth = _case(rng)
    with pytest.raises(MarkerPoseError, match="4 finite"):
        pose_pnp(uv[:3], K, SIZE_M)
    with pytest.raises(MarkerPoseError, match="size"):
        pose_pnp(uv, K, 0.0)
    with pytest.raises(MarkerPoseError, match="depth points inside the code"):
        pose_plane(uv, np.full((H, W), np.nan), K, SIZE_M)
    with pytest.raises(MarkerPoseError, match="camera matrix"):
        pose_plane(uv, depth, np.zeros((3, 3)), SIZE_M)
