"""The marker-link estimator (thesis ch. 5.3) against exact ground truth.

The rigid fit is checked on seeded random transforms; the whole estimator on pairs of
simulated D415 captures of one code on the hull section (stereo depth noise, exact
camera poses), one hand-picked pair and eight seeded random ones.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from backend.perception import decode_markers
from backend.stitching import StitchingError
from backend.stitching.feature_link import (
    FeatureLink,
    FeatureLinkError,
    link_by_features,
    weighted_rigid_fit,
)
from sim.capture import Capture, capture_station, project_points
from sim.scene import load_scene
from sim.world import MarkerTruth, World, build_world

CODE = "hullscan:hull_section:M1"


def _random_T(rng: np.random.Generator) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
    T[:3, 3] = rng.uniform(-1.0, 1.0, 3)
    return T


def _error(T_est: np.ndarray, T: np.ndarray) -> tuple[float, float]:
    """Position [mm] and rotation [mrad] error."""
    dR = T_est[:3, :3] @ T[:3, :3].T
    angle = np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1))
    return float(np.linalg.norm(T_est[:3, 3] - T[:3, 3]) * 1e3), float(angle * 1e3)


# ---------------------------------------------------------------- the rigid fit


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(3, 80), st.booleans())
def test_rigid_fit_is_exact_without_noise(seed: int, n: int, weighted: bool) -> None:
    rng = np.random.default_rng(seed)
    T = _random_T(rng)
    P_b = rng.uniform(-1.0, 1.0, (n, 3))
    P_a = P_b @ T[:3, :3].T + T[:3, 3]
    w = rng.uniform(0.01, 10.0, n) if weighted else None
    est = weighted_rigid_fit(P_a, P_b, w)
    assert np.abs(est - T).max() < 1e-9
    assert np.linalg.det(est[:3, :3]) == pytest.approx(1.0, abs=1e-12)


def test_rigid_fit_of_a_plane_is_a_rotation_not_a_reflection() -> None:
    rng = np.random.default_rng(2)
    T = _random_T(rng)
    P_b = np.column_stack([rng.uniform(-1, 1, (30, 2)), np.zeros(30)])  # coplanar
    est = weighted_rigid_fit(P_b @ T[:3, :3].T + T[:3, 3], P_b)
    assert np.abs(est - T).max() < 1e-9


def test_mle_weights_beat_equal_weights_when_noise_grows_with_range() -> None:
    # Noise σ ∝ sqrt(|P_a|² + |P_b|²) per axis (thesis Eq. 5.2-5.7), points 0.3-3 m away.
    rng = np.random.default_rng(5)
    err_w, err_u = [], []
    for _ in range(300):
        T = _random_T(rng)
        P_b = np.column_stack([rng.uniform(-1, 1, (60, 2)), rng.uniform(0.3, 3.0, 60)])
        P_a = P_b @ T[:3, :3].T + T[:3, 3]
        sigma = 0.002 * np.sqrt(np.sum(P_a**2, axis=1) + np.sum(P_b**2, axis=1))
        P_a = P_a + rng.normal(size=P_a.shape) * sigma[:, None]
        w = 1.0 / (np.sum(P_a**2, axis=1) + np.sum(P_b**2, axis=1))
        err_w.append(_error(weighted_rigid_fit(P_a, P_b, w), T))
        err_u.append(_error(weighted_rigid_fit(P_a, P_b), T))
    ratio = np.mean(err_w, axis=0) / np.mean(err_u, axis=0)
    # measured (seed 5): 0.80 in position, 0.83 in rotation
    assert ratio[0] < 0.82 and ratio[1] < 0.85, ratio


def test_rigid_fit_rejects_what_fixes_no_transform() -> None:
    P = np.random.default_rng(0).uniform(size=(5, 3))
    with pytest.raises(FeatureLinkError, match=r"both be \(N, 3\)"):
        weighted_rigid_fit(P, P[:4])
    with pytest.raises(FeatureLinkError, match="at least 3 point pairs"):
        weighted_rigid_fit(P[:2], P[:2])
    with pytest.raises(FeatureLinkError, match="weights"):
        weighted_rigid_fit(P, P, -np.ones(5))
    line = np.outer(np.arange(5.0), [1.0, 2.0, 3.0])
    with pytest.raises(FeatureLinkError, match="collinear"):
        weighted_rigid_fit(line, line)


# ------------------------------------------------------- simulated capture pairs


@pytest.fixture(scope="module")
def world() -> World:
    return build_world(load_scene("hull_section"))


@pytest.fixture(scope="module")
def code(world: World) -> MarkerTruth:
    return next(m for m in world.markers_in_base(0) if m.payload == CODE)


@pytest.fixture(scope="module")
def pair(world: World, code: MarkerTruth) -> tuple[Capture, Capture]:
    """Station 0 at 0.45 m and 0.55 m from the code, aimed 3.6 cm apart."""
    centre = code.corners_cell.mean(axis=0)
    a = capture_station(world, 0, look_at=centre, distance=0.45, seed=1)
    b = capture_station(
        world, 0, look_at=centre + np.array([0.03, -0.02, 0.0]), distance=0.55, seed=2
    )
    return a, b


@pytest.fixture(scope="module")
def random_pairs(world: World, code: MarkerTruth) -> list[tuple[Capture, Capture]]:
    """Eight pairs aimed within ±3 cm of the code's centre from 0.45-0.55 m.

    The robot's capture motion picks each view, so the optical axes of a pair differ by
    up to 60° (pair 6), with the code turned by 90° between them.
    """
    rng = np.random.default_rng(11)
    centre = code.corners_cell.mean(axis=0)
    out = []
    for k in range(8):
        a, b = (
            capture_station(
                world,
                0,
                look_at=centre + rng.uniform(-0.03, 0.03, 3),
                distance=float(rng.uniform(0.45, 0.55)),
                seed=10 * k + j,
            )
            for j in range(2)
        )
        out.append((a, b))
    return out


def _truth(a: Capture, b: Capture) -> np.ndarray:
    return np.asarray(np.linalg.inv(a.T_base_camera) @ b.T_base_camera)


def _corners(c: Capture, code: MarkerTruth) -> np.ndarray:
    return project_points(c.K, c.T_base_camera, code.corners_cell)


def _link(a: Capture, b: Capture, **kw: Any) -> FeatureLink:
    return link_by_features(a.rgb, a.depth_m, a.K, b.rgb, b.depth_m, b.K, **kw)


def _report(link: FeatureLink, T: np.ndarray) -> str:
    dt, dr = _error(link.T_a_b, T)
    return (
        f"{dt:.3f} mm, {dr:.3f} mrad, SSIM {link.ssim:.3f}, {link.n_matches} matches, "
        f"{link.n_inliers} inliers, rms {link.rms_m * 1e3:.3f} mm"
    )


def test_decoded_code_links_two_views(pair: tuple[Capture, Capture], code: MarkerTruth) -> None:
    a, b = pair
    found_a = {m.payload: m.corners_px for m in decode_markers(a.rgb)}
    found_b = {m.payload: m.corners_px for m in decode_markers(b.rgb)}
    link = _link(a, b, corners_a=found_a[CODE], corners_b=found_b[CODE])
    T = _truth(a, b)
    dt, dr = _error(link.T_a_b, T)
    msg = _report(link, T)
    # measured: 0.208 mm, 0.526 mrad, SSIM 0.896, 321 matches, 236 inliers, rms 0.356 mm,
    # corners 0.52 px (thesis at 0.5 m: ±2.5 mm, ±5 mrad, SSIM >= 0.97). The simulator
    # renders one ray per pixel (aliased module edges that resample differently in each
    # view) and shades by a headlight that moves with the camera, which costs SSIM: two
    # captures from one pose score 0.98.
    assert dt < 0.25 and dr < 0.6, msg
    assert link.ssim > 0.88 and link.n_inliers > 220, msg
    assert link.rms_m < 0.0004, msg
    # The homography carries b's true code corners onto a's.
    uv = cv2.perspectiveTransform(_corners(b, code)[None], link.H_a_b)[0]
    assert np.abs(uv - _corners(a, code)).max() < 0.6, msg


def test_whole_image_baseline_links_the_same_pair(pair: tuple[Capture, Capture]) -> None:
    a, b = pair
    link = _link(a, b)
    T = _truth(a, b)
    dt, dr = _error(link.T_a_b, T)
    # measured: 0.098 mm, 0.317 mrad, SSIM 0.938, 417 matches, 306 inliers; on this
    # evenly textured hull the background helps rather than hurts (unlike Fig. 5.8)
    assert dt < 0.12 and dr < 0.35, _report(link, T)
    assert link.n_matches > 400, _report(link, T)


def test_seeded_random_pairs(
    random_pairs: list[tuple[Capture, Capture]], code: MarkerTruth
) -> None:
    errors, ssims, inliers, reports = [], [], [], []
    for a, b in random_pairs:
        link = _link(a, b, corners_a=_corners(a, code), corners_b=_corners(b, code))
        T = _truth(a, b)
        errors.append(_error(link.T_a_b, T))
        ssims.append(link.ssim)
        inliers.append(link.n_inliers)
        reports.append(_report(link, T))
    e = np.array(errors)
    msg = "\n".join(reports)
    # measured (seed 11): position p50 0.41 mm, max 0.74 mm; rotation p50 0.91 mrad,
    # max 1.70 mrad; SSIM 0.798-0.914; 143-293 inliers
    assert np.median(e[:, 0]) < 0.45 and e[:, 0].max() < 0.8, msg
    assert np.median(e[:, 1]) < 1.0 and e[:, 1].max() < 1.8, msg
    assert min(ssims) > 0.79 and min(inliers) > 130, msg


# -------------------------------------------------------------------- bad input


def test_textureless_images_are_named(pair: tuple[Capture, Capture]) -> None:
    a, _ = pair
    flat = np.full_like(a.rgb, 128)
    with pytest.raises(FeatureLinkError, match="only 0 SIFT matches") as info:
        link_by_features(flat, a.depth_m, a.K, flat, a.depth_m, a.K)
    assert isinstance(info.value, StitchingError)


def test_no_overlap_is_named(pair: tuple[Capture, Capture], code: MarkerTruth) -> None:
    a, _ = pair
    noise = np.random.default_rng(4).integers(0, 256, a.rgb.shape, dtype=np.uint8)
    with pytest.raises(FeatureLinkError, match=r"SIFT matches|within 0\.8 px"):
        link_by_features(a.rgb, a.depth_m, a.K, noise, a.depth_m, a.K, corners_a=_corners(a, code))


def test_no_depth_is_named(pair: tuple[Capture, Capture], code: MarkerTruth) -> None:
    a, b = pair
    kw = {"corners_a": _corners(a, code), "corners_b": _corners(b, code)}
    empty = np.zeros_like(b.depth_m)
    with pytest.raises(FeatureLinkError, match="with depth at both ends"):
        link_by_features(a.rgb, a.depth_m, a.K, b.rgb, empty, b.K, **kw)


def test_malformed_input_is_named(pair: tuple[Capture, Capture]) -> None:
    a, b = pair
    with pytest.raises(FeatureLinkError, match="depth_b must be"):
        link_by_features(a.rgb, a.depth_m, a.K, b.rgb, b.depth_m[:10], b.K)
    with pytest.raises(FeatureLinkError, match="camera matrix"):
        link_by_features(a.rgb, a.depth_m, np.zeros((3, 3)), b.rgb, b.depth_m, b.K)
    with pytest.raises(FeatureLinkError, match="uint8 image"):
        link_by_features(a.rgb.astype(float), a.depth_m, a.K, b.rgb, b.depth_m, b.K)
    with pytest.raises(FeatureLinkError, match="4 finite"):
        link_by_features(a.rgb, a.depth_m, a.K, b.rgb, b.depth_m, b.K, corners_a=np.zeros((3, 2)))
