"""Surface map frame, heat-map rendering, twin sampling and meshing against ground truth."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from backend.core.transforms import so3_exp
from backend.ndt import colormap
from backend.reconstruction import (
    ReconstructionError,
    ball_pivot_mesh,
    distance_to_mesh,
    fit_surface_frame,
    render_heatmap,
    surface_points,
)
from backend.reconstruction.heatmap import NO_DATA_RGB, colorize
from backend.reconstruction.twin import UNSCANNED_RGB, colour_twin


def test_surface_frame_round_trip_and_axes() -> None:
    rng = np.random.default_rng(0)
    R = so3_exp(np.array([0.3, -0.2, 0.5]))
    ab = rng.uniform(-0.1, 0.1, (200, 2))
    p = np.column_stack([ab, np.zeros(200)]) @ R.T + [0.5, 0.1, 0.3]
    f = fit_surface_frame(p, np.tile(R[:, 0], (5, 1)) * [[1], [-1], [1], [-1], [1]], R[:, 2])
    assert np.allclose(f.normal_base, R[:, 2], atol=1e-9)
    assert np.allclose(f.T_base_map[:3, 0], R[:, 0], atol=1e-9)
    q = f.to_2d(p)
    assert np.allclose(f.to_3d(q), p, atol=1e-12)
    assert np.allclose(q - q.mean(axis=0), ab - ab.mean(axis=0), atol=1e-12)
    with pytest.raises(ReconstructionError, match="at least 3"):
        fit_surface_frame(p[:2], p[:2], R[:, 2])


def test_heatmap_has_axes_colour_bar_and_grey_gaps() -> None:
    img = np.arange(20 * 30, dtype=float).reshape(20, 30)
    img[5:8, 5:8] = np.nan
    scanned = np.ones(img.shape, dtype=bool)
    scanned[15:, 20:] = False
    out = render_heatmap(img, [0.0, 0.0], 0.002, title="t", unit="a.u.", scanned=scanned)
    assert out.ndim == 3 and out.shape[2] == 4 and out.shape[1] > 30 * 8
    # Scanned cells without a value are grey; un-scanned cells are transparent.
    assert (np.all(out == (90, 90, 90, 255), axis=2)).sum() == 9 * 64
    assert (out[..., 3] == 0).sum() == 5 * 10 * 64
    ok, buf = cv2.imencode(".png", out)
    assert ok and len(buf) > 1000


def test_twin_from_samples_of_a_cylinder() -> None:
    """Track-like samples of a 1.2 m radius cylinder → mesh within 0.1 mm of it."""
    import trimesh

    r = 1.2
    xs = np.arange(-0.1, 0.1, 0.0005)
    lines = np.arange(-0.08, 0.081, 0.02)
    poses = []
    for y in lines:
        for x in xs:
            th = x / r
            p = np.array([r * np.sin(th), y, r * np.cos(th)])
            z_tool = -np.array([np.sin(th), 0.0, np.cos(th)])
            x_tool = np.array([np.cos(th), 0.0, -np.sin(th)])
            M = np.eye(4)
            M[:3, :3] = np.column_stack([x_tool, np.cross(z_tool, x_tool), z_tool])
            M[:3, 3] = p
            poses.append(M)
    T = np.asarray(poses)
    offs = np.array([[0.0, -0.04], [0.0346, 0.02], [-0.0346, 0.02]])
    lp = np.empty((len(T), 3, 3))
    for k, (dx, dy) in enumerate(offs):
        q = T[:, :3, 3] + dx * T[:, :3, 0] + dy * T[:, :3, 1]
        th = np.arctan2(q[:, 0], q[:, 2])
        lp[:, k] = np.column_stack([r * np.sin(th), q[:, 1], r * np.cos(th)])
    P, N = surface_points(lp, T, np.ones(len(T), dtype=bool))
    mesh = ball_pivot_mesh(P, N)
    assert len(mesh.faces) > 500
    cyl = trimesh.creation.cylinder(radius=r, height=1.0, sections=2048)
    T_axis = np.eye(4)
    T_axis[:3, :3] = so3_exp(np.array([np.pi / 2, 0.0, 0.0]))  # cylinder axis z → y
    cyl.apply_transform(T_axis)
    d = distance_to_mesh(mesh.vertices, cyl)
    assert np.sqrt(np.mean(d**2)) < 1e-4
    assert mesh.area > 0.8 * 0.2 * 0.2


def test_png_and_twin_colours_are_the_shared_map() -> None:
    """The C-scan PNGs (BGR) and the twin's vertex colours use backend.ndt.colormap."""
    v = np.array([[0.0, 0.25, np.nan], [0.5, 0.75, 1.0]])
    bgr = colorize(v, 0.0, 1.0)
    np.testing.assert_array_equal(bgr[..., ::-1], colormap(v, 0.0, 1.0, nan_rgb=NO_DATA_RGB))

    import trimesh

    mesh = trimesh.Trimesh(np.eye(3), [[0, 1, 2]], process=False)
    layers = {"scanned": np.array([1.0, 1.0, 0.0]), "amplitude": np.array([0.0, np.nan, 1.0])}
    colour_twin(mesh, layers, "amplitude")
    assert isinstance(mesh.visual, trimesh.visual.ColorVisuals)
    rgba = np.asarray(mesh.visual.vertex_colors)
    np.testing.assert_array_equal(rgba[0, :3], colormap([0.0], 0.0, 1.0)[0])  # lo of [0, 0]
    np.testing.assert_array_equal(rgba[1, :3], NO_DATA_RGB)
    np.testing.assert_array_equal(rgba[2, :3], UNSCANNED_RGB)
