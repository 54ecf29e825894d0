"""Image board, click rays and display clouds against the pinhole model."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from backend.core.transforms import look_at, transform_points
from backend.ndt import colormap
from backend.perception.cloud import backproject
from frontend.viewer import _geometry as geo

K = np.array([[1004.6, 0.0, 640.3], [0.0, 1004.6, 359.2], [0.0, 0.0, 1.0]])
W, H = 1280, 720


def _camera() -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = look_at([1.0, -0.5, 0.8], [0.2, 0.6, 0.3])[:3, :3]
    T[:3, 3] = [1.0, -0.5, 0.8]
    return T


def _pixel_point(T: np.ndarray, u: float, v: float, depth: float) -> np.ndarray:
    p_cam = np.linalg.inv(K) @ np.array([u, v, 1.0]) * depth
    return np.asarray(transform_points(T, p_cam[None])[0])


def test_board_covers_the_field_of_view() -> None:
    b = geo.image_board(K, _camera(), W, H, depth_m=0.25)
    assert b.width_m == pytest.approx(W / K[0, 0] * 0.25, rel=1e-12)
    assert b.height_m == pytest.approx(H / K[1, 1] * 0.25, rel=1e-12)
    # viser shows images OpenCV-style: the board's axes are the camera's, centred on the axis.
    np.testing.assert_allclose(b.T_base_board[:3, :3], b.T_base_camera[:3, :3])
    off = np.linalg.inv(b.T_base_camera) @ np.r_[b.position, 1.0]
    np.testing.assert_allclose(
        off[:3],
        [(W / 2 - 0.5 - K[0, 2]) / K[0, 0] * 0.25, (H / 2 - 0.5 - K[1, 2]) / K[1, 1] * 0.25, 0.25],
    )


@settings(max_examples=60, deadline=None)
@given(
    u=st.floats(0, W - 1),
    v=st.floats(0, H - 1),
    eye=st.tuples(*[st.floats(-1.0, 1.0)] * 3),
)
def test_click_from_any_viewpoint_gives_the_pixel(
    u: float, v: float, eye: tuple[float, float, float]
) -> None:
    T = _camera()
    b = geo.image_board(K, T, W, H, depth_m=0.25)
    target = _pixel_point(T, u, v, 0.25)
    origin = T[:3, 3] + 0.5 * np.asarray(eye) - 0.6 * T[:3, 2]  # behind the camera
    uv = geo.ray_to_pixel(b, origin, target - origin)
    assert uv is not None
    np.testing.assert_allclose(uv, [u, v], atol=1e-6)


def test_rays_that_miss_the_board() -> None:
    T = _camera()
    b = geo.image_board(K, T, W, H)
    outside = _pixel_point(T, W + 40, 100, 0.25)
    o = T[:3, 3] - 0.3 * T[:3, 2]
    assert geo.ray_to_pixel(b, o, outside - o) is None
    # Pointing away from the board.
    assert geo.ray_to_pixel(b, o, -T[:3, 2]) is None


def test_board_points_project_back_to_their_pixels() -> None:
    T = _camera()
    b = geo.image_board(K, T, W, H)
    uv = np.array([[10.0, 20.0], [640.0, 360.0], [1200.5, 700.25]])
    p = geo.pixels_to_board_points(b, uv)
    p_cam = transform_points(np.linalg.inv(T), p)
    proj = (p_cam @ K.T)[:, :2] / p_cam[:, 2:3]
    np.testing.assert_allclose(proj, uv, atol=1e-9)
    np.testing.assert_allclose(p_cam[:, 2], b.depth_m - 1e-3, atol=1e-12)


def test_display_cloud_is_float32_exact_to_a_micrometre() -> None:
    rng = np.random.default_rng(3)
    depth = rng.uniform(0.4, 1.6, (H, W)).astype(np.float32)
    depth[rng.random((H, W)) < 0.1] = 0.0
    rgb = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
    T = _camera()
    T[:3, 3] += [2.0, 1.0, 0.5]  # metres from the origin, where float16 would be cm-coarse
    pts, cols = geo.display_cloud(depth, rgb, K, T)
    ref = backproject(depth, K, T)
    assert pts.dtype == np.float32 and pts.shape == ref.points.shape
    assert np.max(np.abs(pts - ref.points)) < 1e-6
    np.testing.assert_array_equal(cols, rgb[ref.pixels[:, 1], ref.pixels[:, 0]])
    # float16 (viser's default) would be off by millimetres here.
    assert np.max(np.abs(ref.points.astype(np.float16) - ref.points)) > 5e-4
    sub, _ = geo.display_cloud(depth, rgb, K, T, stride=2)
    assert len(sub) == int(np.count_nonzero(depth[::2, ::2] >= 0.3))


def test_colorbar_is_the_shared_ndt_colour_map() -> None:
    bar = geo.colorbar_image(100, 10)
    assert bar.shape == (10, 100, 3)
    np.testing.assert_array_equal(bar[0, 0], [68, 1, 84])
    np.testing.assert_array_equal(bar[0, -1], [253, 231, 37])
    np.testing.assert_array_equal(bar[0], colormap(np.linspace(0.0, 1.0, 100), 0.0, 1.0))
    np.testing.assert_array_equal(bar[9], bar[0])
