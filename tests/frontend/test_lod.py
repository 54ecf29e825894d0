"""Display level of detail: budgets, bounds, and layers carried to the decimated twin."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from backend.ndt import colormap
from frontend.viewer._lod import decimate_mesh, subsample_cloud
from frontend.viewer._results import UNSCANNED_RGB, TwinView
from frontend.viewer.errors import ViewerError


def _depth_image_cloud(width: int = 640, height: int = 360) -> np.ndarray:
    """Back-projected rays onto a tilted plane: dense near the camera, sparse far away."""
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    z = 0.8 + 0.8 * v / height
    f = 0.7 * width
    return np.stack([(u - width / 2) / f * z, (v - height / 2) / f * z, z], -1).reshape(-1, 3)


def _wavy_grid(n: int) -> tuple[np.ndarray, np.ndarray]:
    """A (n+1)² vertex height field with 2n² triangles over [-0.5, 0.5]² [m]."""
    x, y = np.meshgrid(np.linspace(-0.5, 0.5, n + 1), np.linspace(-0.5, 0.5, n + 1))
    z = 0.05 * np.sin(8 * x) * np.cos(8 * y)
    verts = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    i = (np.arange(n)[:, None] * (n + 1) + np.arange(n)[None, :]).ravel()
    faces = np.concatenate(
        [np.stack([i, i + 1, i + n + 2], 1), np.stack([i, i + n + 2, i + n + 1], 1)]
    )
    return verts, faces


@pytest.mark.parametrize("budget", [5_000, 20_000, 60_000])
def test_cloud_budget_respected_and_nearly_filled(budget: int) -> None:
    p = _depth_image_cloud()
    keep = subsample_cloud(p, max_points=budget)
    assert 0.8 * budget <= len(keep) <= budget
    assert np.all(np.diff(keep) > 0), "indices are sorted and unique"


def test_cloud_subsample_keeps_bounds_and_evens_density() -> None:
    p = _depth_image_cloud()
    keep = subsample_cloud(p, max_points=20_000)
    sub = p[keep]
    np.testing.assert_array_equal(sub.min(axis=0), p.min(axis=0))
    np.testing.assert_array_equal(sub.max(axis=0), p.max(axis=0))
    # Every full-cloud point has a displayed one nearby: no holes larger than a few voxels.
    d, _ = cKDTree(sub).query(p)
    spacing = np.sqrt(np.ptp(p[:, 0]) * np.ptp(p[:, 2] / 0.8) / len(sub))
    assert d.max() < 3 * spacing
    # Near rows (dense in the image) are thinned more than far ones: density evens out.
    near, far = p[:, 2] < 1.0, p[:, 2] > 1.4
    kept_near = np.isin(np.flatnonzero(near), keep).mean()
    kept_far = np.isin(np.flatnonzero(far), keep).mean()
    assert kept_far > 1.5 * kept_near


def test_cloud_full_resolution_returns_everything() -> None:
    p = _depth_image_cloud(64, 36)
    np.testing.assert_array_equal(subsample_cloud(p, max_points=None), np.arange(len(p)))
    np.testing.assert_array_equal(subsample_cloud(p, max_points=len(p)), np.arange(len(p)))
    with pytest.raises(ViewerError, match="at least 6 points"):
        subsample_cloud(p, max_points=3)


def test_mesh_budget_respected_and_bounds_kept() -> None:
    v, f = _wavy_grid(100)  # 20 000 triangles
    dm = decimate_mesh(v, f, max_faces=4_000)
    assert 0.9 * 4_000 <= len(dm.faces) <= 4_000
    assert dm.full_faces == len(f) and not dm.is_full
    assert dm.source.shape == (len(dm.vertices),)
    np.testing.assert_allclose(dm.vertices.min(axis=0), v.min(axis=0), atol=0.01)
    np.testing.assert_allclose(dm.vertices.max(axis=0), v.max(axis=0), atol=0.01)
    # The decimated surface stays on the full one (within a few mm for a 5 cm wave).
    z_true = 0.05 * np.sin(8 * dm.vertices[:, 0]) * np.cos(8 * dm.vertices[:, 1])
    assert np.abs(dm.vertices[:, 2] - z_true).max() < 0.004


def test_mesh_full_resolution_is_the_mesh() -> None:
    v, f = _wavy_grid(20)
    for budget in (None, len(f)):
        dm = decimate_mesh(v, f, max_faces=budget)
        assert dm.is_full
        np.testing.assert_array_equal(dm.faces, f)
        np.testing.assert_array_equal(dm.layer(np.arange(len(v))), np.arange(len(v)))


def test_twin_layer_colours_follow_the_field_on_the_decimated_mesh() -> None:
    import trimesh

    v, f = _wavy_grid(120)
    field = np.hypot(v[:, 0], v[:, 1])  # a known C-scan-like field [m from the centre]
    scanned = v[:, 0] < 0.2  # a band at +x is not scanned
    twin = TwinView(
        trimesh.Trimesh(v, f, process=False), {"amplitude": field}, {"amplitude": ""}, scanned
    )
    colours, (lo, hi) = twin.colours("amplitude", show_unscanned=True)
    dm = decimate_mesh(twin.mesh.vertices, twin.mesh.faces, max_faces=3_000)
    shown = dm.layer(colours)
    assert shown.shape == (len(dm.vertices), 3)
    # Colours on the display mesh are the field's colours at the display vertices' positions.
    is_unscanned = np.all(shown == UNSCANNED_RGB, axis=1)
    x = dm.vertices[:, 0]
    assert np.all(is_unscanned[x > 0.2 + 0.02]) and not np.any(is_unscanned[x < 0.2 - 0.02])
    expected = colormap(np.hypot(x, dm.vertices[:, 1]), lo, hi)
    err = np.abs(shown.astype(int) - expected.astype(int)).max(axis=1)
    # One full-resolution vertex spacing (8 mm) of the field moves a colour by < 12 levels.
    assert np.percentile(err[~is_unscanned], 99) < 12
