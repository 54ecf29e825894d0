"""D415 model: depth noise matches the model, dropouts, determinism, QR codes decode."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from backend.core.transforms import look_at, transform_points
from sim.camera import D415Spec, render_rgbd
from sim.capture import project_points
from sim.scene import load_scene, scene_from_dict
from sim.world import World, build_world


def _flat_world(noise_model: str) -> World:
    return build_world(
        scene_from_dict(
            {
                "name": "flat",
                "part": {"kind": "holed_plate", "params": {"width": 4.0, "depth": 4.0}},
                "floor": {"enabled": False},
                "stations": [{"name": "s", "pose": {"xyz": [0, 0, 0]}}],
                "camera": {"noise_model": noise_model},
            }
        )
    )


def test_intrinsics() -> None:
    spec = D415Spec()
    K = spec.intrinsics.K
    assert (spec.width, spec.height) == (1280, 720)
    assert K[0, 0] == pytest.approx(1004.6, abs=0.1) and K[1, 1] == K[0, 0]
    assert spec.depth_sigma(np.array([0.5]))[0] == pytest.approx(0.362e-3, abs=2e-6)
    assert spec.depth_sigma(np.array([1.0]))[0] == pytest.approx(1.448e-3, abs=5e-6)


@pytest.mark.parametrize("noise_model", ["stereo", "radial"])
@pytest.mark.parametrize("distance", [0.5, 1.0])
def test_flat_target_depth_residual_matches_model(noise_model: str, distance: float) -> None:
    world = _flat_world(noise_model)
    spec = D415Spec(noise_model=noise_model)  # type: ignore[arg-type]
    T = look_at([0.0, 0.0, distance], [0.0, 0.0, 0.0], up=[0.0, 1.0, 0.0])
    _, depth = render_rgbd(world, T, np.random.default_rng(0), spec)
    valid = depth > 0
    assert valid.mean() > 0.99
    if noise_model == "stereo":
        residual = depth[valid] - distance  # frontal plane: true depth = distance everywhere
        model = spec.depth_sigma(np.array([distance]))[0]
    else:  # radial: range error ∝ range, so normalise per pixel by its true range
        _, r_true = _true_ranges(spec, distance)
        r = depth / _cos_axis(spec)
        residual = (r[valid] - r_true[valid]) / r_true[valid]
        model = spec.radial_sigma
    assert abs(residual.mean()) < 0.05 * model
    assert residual.std() == pytest.approx(model, rel=0.15)


def _cos_axis(spec: D415Spec) -> np.ndarray:
    K = spec.intrinsics.K
    u, v = np.meshgrid(np.arange(spec.width), np.arange(spec.height))
    x, y = (u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]
    return 1.0 / np.sqrt(1 + x**2 + y**2)


def _true_ranges(spec: D415Spec, distance: float) -> tuple[np.ndarray, np.ndarray]:
    c = _cos_axis(spec)
    return c, distance / c


def test_determinism_and_seed_dependence() -> None:
    world = _flat_world("stereo")
    T = look_at([0.1, 0.0, 0.6], [0.0, 0.0, 0.0], up=[0.0, 1.0, 0.0])
    a = render_rgbd(world, T, np.random.default_rng(3))
    b = render_rgbd(world, T, np.random.default_rng(3))
    c = render_rgbd(world, T, np.random.default_rng(4))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[1], c[1])


def test_dropouts_range_grazing_specular_and_edges() -> None:
    world = _flat_world("stereo")
    spec = D415Spec()
    # Closer than the minimum range: nothing.
    _, d = render_rgbd(
        world, look_at([0, 0, 0.25], [0, 0, 0], up=[0, 1, 0]), np.random.default_rng(0)
    )
    assert np.count_nonzero(d) == 0
    # Grazing view: pixels beyond 78° incidence are dropped, the rest kept.
    T = look_at([0.0, -2.0, 0.35], [0.0, 0.0, 0.0], up=[0, 0, 1])
    _, d = render_rgbd(world, T, np.random.default_rng(0), spec)
    rows_valid = (d > 0).mean(axis=1)
    # Row 300 sees the plane at ~83° incidence, row 600 at ~72°.
    assert rows_valid[600] > 0.9 and rows_valid[300] < 0.05
    # Specular patch on the hull: glare hole in the depth where the view is near-normal.
    hull = build_world(load_scene("hull_section"))
    sp = hull.part.specular[0].T_part_patch
    c = transform_points(hull.T_cell_part, sp[:3, 3][None])[0]
    n = hull.T_cell_part[:3, :3] @ sp[:3, 2]
    T = look_at(c + 0.6 * n, c)
    _, d = render_rgbd(hull, T, np.random.default_rng(0), spec)
    assert d[360, 640] == 0 and d[360, 1270] > 0
    # Depth discontinuity at the silhouette: the outermost sphere pixels are dropped.
    sphere = build_world(load_scene("sphere"))
    T = look_at([0.0, -0.5, 0.745], [0.0, 0.0, 0.745], up=[0, 0, 1])
    _, d = render_rgbd(sphere, T, np.random.default_rng(0), spec)
    row = d[300]
    on = np.flatnonzero((row > 0) & (row < 0.6))
    assert len(on) > 300
    assert row[on.min() - 1] == 0 and row[on.max() + 1] == 0


def _marker_views(world: World, n: int, rng: np.random.Generator) -> list[tuple[int, np.ndarray]]:
    views = []
    for i in range(n):
        k = i % len(world.part.markers)
        m = world.part.markers[k]
        c = transform_points(world.T_cell_part, m.T_part_marker[:3, 3][None])[0]
        R = world.T_cell_part[:3, :3] @ m.T_part_marker[:3, :3]
        dist = rng.uniform(0.4, 0.8)
        tilt = np.radians(rng.uniform(0.0, 45.0))
        az = rng.uniform(0, 2 * np.pi)
        view = R @ np.array([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)])
        up = R @ np.array([np.sin(r := rng.uniform(-0.5, 0.5)), np.cos(r), 0.0])
        views.append((k, look_at(c + dist * view, c + rng.normal(0, 0.02, 3), up=up)))
    return views


@pytest.mark.parametrize(("scene", "n"), [("hull_section", 10), ("cfrp_plate", 10)])
def test_qr_codes_decode_and_match_truth(scene: str, n: int) -> None:
    world = build_world(load_scene(scene))
    rng = np.random.default_rng(42)
    spec = D415Spec()
    detector = cv2.QRCodeDetector()
    decoded, corner_err = 0, []
    for k, T in _marker_views(world, n, rng):
        rgb, _ = render_rgbd(world, T, rng, spec)
        ok, texts, pts, _ = detector.detectAndDecodeMulti(rgb)
        truth = world.markers[k]
        if not ok or truth.payload not in texts:
            continue
        decoded += 1
        uv = project_points(spec.intrinsics.K, T, truth.corners_cell)
        corner_err.append(np.abs(pts[list(texts).index(truth.payload)] - uv).max())
    assert decoded >= 0.9 * n
    assert np.median(corner_err) < 3.0 and max(corner_err) < 6.0
