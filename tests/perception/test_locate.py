"""Locating the part: DBSCAN closest cluster, SSIM change regions (SPEC §5.1)."""

from __future__ import annotations

import numpy as np
import pytest

from backend.perception.cloud import backproject
from backend.perception.errors import LocateError
from backend.perception.locate import SLENDER_M, locate_large, locate_small
from tests.perception.synthetic import HullScene, render


def test_large_part_is_the_closest_cluster() -> None:
    s = HullScene()
    c = render(s, eye=(0.5, 0.0, 0.45), target=(1.3, 0.0, 0.35), width=640, height=360)
    depth = c.depth_m.copy()
    depth[20:30, 20:30] = 0.45  # a reflection floating in front of the part: too small
    depth[250:360, 500:640] = 2.5  # something large behind the part: farther
    part = c.part_hit.copy()
    part[20:30, 20:30] = part[250:360, 500:640] = False
    cloud = backproject(depth, c.K, c.T_base_camera)
    res = locate_large(cloud)
    truth = cloud.in_mask(part)
    iou = (res.mask & truth).sum() / (res.mask | truth).sum()
    assert iou > 0.97
    assert (res.cluster_sizes >= 500).sum() >= 2  # part and the far object


def test_with_a_region_the_part_is_the_cluster_most_inside_it() -> None:
    """A panel nearer the camera than the part is the closest cluster; a region drawn on
    the part beside it selects the part."""
    s = HullScene()
    c = render(s, eye=(0.5, 0.0, 0.45), target=(1.3, 0.0, 0.35), width=640, height=360)
    depth = c.depth_m.copy()
    depth[:, 20:260] = 0.55  # a panel in front of the part, at the left: 0.26 m wide
    part = c.part_hit.copy()
    part[:, :260] = False  # the panel cuts off the strip left of it: another cluster
    cloud = backproject(depth, c.K, c.T_base_camera)
    panel = np.zeros(depth.shape, dtype=bool)
    panel[:, 20:260] = True
    assert (locate_large(cloud).image_mask & panel).sum() > 0.9 * panel.sum()  # the closest
    region = np.zeros(depth.shape, dtype=bool)
    region[60:300, 290:600] = True  # on the part, beside the panel
    res = locate_large(cloud, region=region)
    truth = cloud.in_mask(part)
    assert (res.mask & truth).sum() / (res.mask | truth).sum() > 0.97


@pytest.mark.parametrize("width_px", [30, 80, 250])
def test_a_rail_or_post_in_front_is_not_the_part(width_px: int) -> None:
    """A rail across the whole view (or a post up it) nearer than the part cuts the part
    in two and is the closest cluster: the part is both halves (one surface across the
    bar's shadow), with or without a region over everything (the halves are 0.16-0.33 m
    broad, the bars 0.03-0.07 m). A bar 250 px (0.22 m at 0.45 m) across is broad: a
    panel in front, the closest cluster, and the part beyond it is not joined to it."""
    s = HullScene()
    c = render(s, eye=(0.5, 0.0, 0.45), target=(1.3, 0.0, 0.35), width=640, height=360)
    for axis in (0, 1):
        depth = c.depth_m.copy()
        bar = np.zeros(depth.shape, dtype=bool)
        lo = (depth.shape[axis] - width_px) // 2
        if axis == 0:
            bar[lo : lo + width_px, :] = True
        else:
            bar[:, lo : lo + width_px] = True
        depth[bar] = 0.45
        cloud = backproject(depth, c.K, c.T_base_camera)
        everything = np.ones(depth.shape, dtype=bool)
        for region in (None, everything):
            res = locate_large(cloud, region=region)
            on_bar = (res.image_mask & bar).sum()
            if width_px * 0.45 / c.K[0, 0] < 0.9 * SLENDER_M:
                assert on_bar == 0
                assert res.image_mask.sum() > 0.97 * (~bar).sum()  # both halves
            else:
                assert on_bar > 0.9 * bar.sum()  # a panel in front is the closest cluster
                assert (res.image_mask & ~bar).sum() < 0.01 * (~bar).sum()


@pytest.mark.parametrize("gap_depth_m", [2.5, 0.0])
def test_two_pieces_in_one_surface_with_nothing_in_front_are_not_joined(
    gap_depth_m: float,
) -> None:
    """The same surface cut by a strip seen through (the background behind it) or without
    depth: nothing in front of the gap, so the nearer piece alone is the part."""
    s = HullScene()
    c = render(s, eye=(0.5, 0.0, 0.45), target=(1.3, 0.0, 0.35), width=640, height=360)
    depth = c.depth_m.copy()
    depth[:, 280:360] = gap_depth_m
    cloud = backproject(depth, c.K, c.T_base_camera)
    res = locate_large(cloud)
    left, right = res.image_mask[:, :280].sum(), res.image_mask[:, 360:].sum()
    assert min(left, right) == 0 and max(left, right) > 0.9 * 280 * 360


def test_small_part_by_ssim() -> None:
    rng = np.random.default_rng(0)
    H, W = 240, 320
    K = np.array([[300.0, 0, 159.5], [0, 300.0, 119.5], [0, 0, 1]])
    # empty cell: a textured wall 2 m away; the part: a 60 x 80 px box 1 m away, other texture
    tex = (rng.random((H // 8, W // 8)) * 255).astype(np.uint8)
    empty = np.repeat(np.repeat(tex, 8, 0), 8, 1)
    empty = np.stack([empty] * 3, -1)
    rgb = empty.copy()
    part_tex = (rng.random((8, 10)) * 255).astype(np.uint8)
    rgb[100:164, 120:200] = np.repeat(np.repeat(part_tex, 8, 0), 8, 1)[..., None]
    depth = np.full((H, W), 2.0, np.float32)
    depth[100:164, 120:200] = 1.0
    depth[10:14, 10:14] = 0.6  # a stray reflection, unchanged in the image
    cloud = backproject(depth, K, np.eye(4))
    res = locate_small(cloud, rgb, empty, pick="largest", min_cluster_points=100)
    truth = np.zeros((H, W), bool)
    truth[100:164, 120:200] = True
    tmask = cloud.in_mask(truth)
    iou = (res.mask & tmask).sum() / (res.mask | tmask).sum()
    assert iou > 0.9
    with pytest.raises(LocateError, match="SSIM change map is empty"):
        locate_small(cloud, empty, empty)


@pytest.mark.parametrize("seed", range(6))
def test_dbscan_gives_open3d_labels(seed: int) -> None:
    """Same labels, numbering included, as Open3D's cluster_dbscan on seeded clouds of
    blobs, a wavy sheet and scattered noise (seeds 1 and 2 have border points next to
    core points of two clusters, which go to the first cluster found)."""
    import open3d as o3d

    from backend.perception.locate import dbscan

    rng = np.random.default_rng(seed)
    blobs = [
        rng.normal(rng.uniform(-0.5, 0.5, 3), rng.uniform(0.01, 0.05), (400, 3)) for _ in range(4)
    ]
    u, v = rng.uniform(0, 0.3, (2, 1500))
    sheet = np.stack([u, v, 0.01 * np.sin(20 * u)], 1) + rng.uniform(-0.4, 0.4, 3)
    noise = rng.uniform(-0.8, 0.8, (300, 3))
    P = rng.permutation(np.concatenate([*blobs, sheet, noise]))
    eps, min_points = rng.uniform(0.015, 0.04), int(rng.integers(4, 15))
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(P))
    expected = np.asarray(pc.cluster_dbscan(eps=eps, min_points=min_points), dtype=np.int32)
    got = dbscan(P, eps, min_points)
    assert expected.max() >= 1 and (expected == -1).any()  # several clusters and noise
    assert np.array_equal(got, expected)


def test_cluster_points_gives_open3d_labels_on_a_capture() -> None:
    """Voxel centroids clustered with the face-linked grid shortcut: the labels of
    Open3D's cluster_dbscan on the same centroids (the part, a post, the floor)."""
    import open3d as o3d

    from backend.perception.locate import cluster_points

    s = HullScene(post=(1.0, -0.3, 0.05, 0.6))
    c = render(s, eye=(0.5, 0.0, 0.45), target=(1.3, 0.0, 0.35), width=640, height=360)
    P = backproject(c.depth_m, c.K, c.T_base_camera).points
    for eps, voxel in ((0.03, 0.01), (0.02, 0.005)):
        got = cluster_points(P, eps_m=eps, min_points=10, voxel_m=voxel)
        ijk = np.floor(P / voxel).astype(np.int64)
        _, inverse, counts = np.unique(ijk, axis=0, return_inverse=True, return_counts=True)
        inverse = inverse.ravel()
        centroids = np.zeros((counts.size, 3))
        np.add.at(centroids, inverse, P)
        centroids /= counts[:, None]
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(centroids))
        want = np.asarray(pc.cluster_dbscan(eps=eps, min_points=10), dtype=np.int32)[inverse]
        assert got.max() >= 1  # more than one cluster
        assert np.array_equal(got, want)
