"""Locate the part in a capture (SPEC §5.1, thesis ch. 4.1.2).

* Large part (bigger than the view): DBSCAN on the cloud; the cluster closest to
  the camera is the part (a slender one — a rail or a post in front — passed over),
  joined by the clusters that continue its surface where something in front cut it in
  two (:mod:`backend.perception.continuation`); outliers (reflections, stray pixels)
  fall out.
* Small part (smaller than the view): SSIM between a calibration image of the empty
  cell and the image with the part → binary map of dissimilar pixels → contours →
  filled regions → back-project → DBSCAN → the largest or the closest cluster.

DBSCAN runs on a voxel-downsampled cloud and the labels are propagated back to every
point through the voxel each point fell in. :func:`dbscan` gives the labels of Open3D's
``cluster_dbscan`` from one k-d tree pair query and the connected components of the
core points.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from backend.core.arrays import F64

from .cloud import PixelCloud, project_to_pixels
from .continuation import continues, shadowed
from .errors import LocateError


@dataclass(frozen=True)
class LocateResult:
    """Which points belong to the part.

    Attributes:
        mask: (N,) True for the part's points: the chosen cluster and the clusters that
            continue its surface across a shadow.
        labels: (N,) DBSCAN label of every point (-1 = noise).
        label: The label chosen as the part.
        cluster_sizes: Points per label, indexed by label.
        image_mask: (H, W) pixels of the part (for display and ROI defaults).
    """

    mask: NDArray[np.bool_]
    labels: NDArray[np.int32]
    label: int
    cluster_sizes: NDArray[np.int64]
    image_mask: NDArray[np.bool_]


_DENSE_CELLS = 1 << 23
"""Voxel grids up to this many cells are numbered through a dense table; larger ones
by sorting the keys."""


_Grid = tuple[NDArray[np.intp], tuple[int, int, int]]


def _voxel_groups(
    xyz: F64, voxel_m: float
) -> tuple[NDArray[np.intp], NDArray[np.int64], _Grid | None]:
    """Voxels of points (3, N): each point's voxel number (voxels in the order of
    their key, as ``np.unique`` numbers them), the points in each voxel and, for a
    dense grid, each voxel's key and the grid's dimensions."""
    ijk = [np.floor(c / voxel_m).astype(np.int64) for c in xyz]
    for c in ijk:
        c -= c.min()
    dims = [int(c.max()) + 1 for c in ijk]
    # One int64 key per voxel: a 1-D look-up is much faster than unique(axis=0).
    keys = (ijk[0] * dims[1] + ijk[1]) * dims[2] + ijk[2]
    cells = dims[0] * dims[1] * dims[2]
    if cells > _DENSE_CELLS:
        _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
        return inverse, counts, None
    occupied = np.zeros(cells, dtype=bool)
    occupied[keys] = True
    uniq = np.flatnonzero(occupied)
    number = np.empty(cells, dtype=np.intp)
    number[uniq] = np.arange(uniq.size)
    inverse = number[keys]
    grid = (uniq, (dims[0], dims[1], dims[2]))
    return inverse, np.bincount(inverse, minlength=uniq.size), grid


def dbscan(points: F64, eps: float, min_points: int) -> NDArray[np.int32]:
    """DBSCAN labels (M,) of points (M, 3), -1 for noise, as Open3D's ``cluster_dbscan``.

    Neighbours are the points closer than ``eps`` (the point itself included); a
    core point has at least ``min_points``. Clusters are the connected components
    of the core points, numbered in the order of their lowest point index; a border
    point (not core, next to a core point) joins the first cluster that reaches it,
    the lowest-numbered cluster among its core neighbours.

    Args:
        points: (M, 3) points [m].
        eps: Neighbourhood radius [m] (strict).
        min_points: Neighbours (itself included) that make a point core.
    """
    return _dbscan(points, eps, min_points, None)


def _dbscan(points: F64, eps: float, min_points: int, grid: _Grid | None) -> NDArray[np.int32]:
    """:func:`dbscan`; with ``grid``, point m lies in the voxel of key ``grid[0][m]``
    and face-adjacent voxels are nearer than ``eps``, which links them for free."""
    from scipy.spatial import cKDTree

    M = points.shape[0]
    labels = np.full(M, -1, dtype=np.int32)
    if M == 0:
        return labels
    tree = cKDTree(points, balanced_tree=False, compact_nodes=False)
    pairs = tree.query_pairs(np.nextafter(eps, 0.0), output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    degree = 1 + np.bincount(i, minlength=M) + np.bincount(j, minlength=M)
    core = degree >= min_points
    core_idx = np.flatnonzero(core)
    if core_idx.size == 0:
        return labels
    comp = _core_components(M, i, j, core, grid)
    # Number the components that hold core points by their lowest core point.
    roots, first = np.unique(comp[core_idx], return_index=True)
    rank = np.empty(int(comp.max()) + 1, dtype=np.int32)
    rank[roots[np.argsort(first, kind="stable")]] = np.arange(roots.size, dtype=np.int32)
    labels[core_idx] = rank[comp[core_idx]]
    # Border points: the lowest label among their core neighbours.
    one = core[i] != core[j]
    ci = core[i[one]]
    border, by = np.where(ci, j[one], i[one]), np.where(ci, i[one], j[one])
    none = np.iinfo(np.int32).max
    lowest = np.full(M, none, dtype=np.int32)
    np.minimum.at(lowest, border, labels[by])
    hit = lowest < none
    labels[hit] = lowest[hit]
    return labels


def _core_components(
    M: int, i: NDArray[np.intp], j: NDArray[np.intp], core: NDArray[np.bool_], grid: _Grid | None
) -> NDArray[np.intp]:
    """(M,) connected component of each core point over the core-core pairs (i, j)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    both = core[i] & core[j]
    a, b, n = i[both], j[both], M
    if grid is not None:
        # Face-adjacent core voxels: their components on the dense grid (6-connected
        # labelling), then only the pairs that join two of those are a graph.
        from scipy import ndimage

        uniq, dims = grid
        occupied = np.zeros(dims[0] * dims[1] * dims[2], dtype=bool)
        occupied[uniq[core]] = True
        face, n = ndimage.label(occupied.reshape(dims))
        face6 = face.ravel()[uniq] - 1  # -1 for points that are not core
        a, b = face6[a], face6[b]
        a, b = a[a != b], b[a != b]
    graph = coo_matrix((np.ones(a.size, dtype=np.int8), (a, b)), (n, n))
    _, comp = connected_components(graph, directed=False)
    return np.asarray(comp if grid is None else np.where(core, comp[face6], -1))


def cluster_points(
    points: F64, *, eps_m: float = 0.02, min_points: int = 10, voxel_m: float = 0.01
) -> NDArray[np.int32]:
    """DBSCAN labels (N,) of points (N, 3) [m], computed on voxel centroids.

    Args:
        points: (N, 3) points [m].
        eps_m: DBSCAN neighbourhood radius between voxel centroids [m]; must exceed
            ``voxel_m`` so neighbouring voxels of one surface connect.
        min_points: Voxels needed in an ``eps_m`` ball for a core voxel.
        voxel_m: Voxel edge [m].

    Returns:
        Label of each point, -1 for noise.
    """
    P = np.asarray(points, dtype=np.float64)
    return _cluster_xyz(np.ascontiguousarray(P.T), eps_m, min_points, voxel_m)


def _cluster_xyz(xyz: F64, eps_m: float, min_points: int, voxel_m: float) -> NDArray[np.int32]:
    """:func:`cluster_points` of points given as (3, N) coordinate rows."""
    if eps_m <= voxel_m:
        raise LocateError(f"eps_m ({eps_m}) must exceed voxel_m ({voxel_m})")
    if xyz.shape[1] == 0:
        return np.zeros(0, dtype=np.int32)
    inverse, counts, grid = _voxel_groups(xyz, voxel_m)
    sums = [np.bincount(inverse, weights=c, minlength=counts.size) for c in xyz]
    centroids = np.stack(sums, axis=1) / counts[:, None]
    # Centroids of face-adjacent voxels are less than sqrt(6) voxels apart.
    linked = grid if eps_m >= 2.5 * voxel_m else None
    return _dbscan(centroids, eps_m, min_points, linked)[inverse]


def _cluster_stats(labels: NDArray[np.int32]) -> NDArray[np.int64]:
    n = int(labels.max()) + 1 if labels.size and labels.max() >= 0 else 0
    return np.bincount(labels[labels >= 0], minlength=n).astype(np.int64)


def _choose(
    cloud: PixelCloud,
    labels: NDArray[np.int32],
    sizes: NDArray[np.int64],
    pick: Literal["closest", "largest"],
    min_cluster_points: int,
) -> int:
    candidates = np.nonzero(sizes >= min_cluster_points)[0]
    if candidates.size == 0:
        raise LocateError(
            f"no cluster has >= {min_cluster_points} points (largest has "
            f"{int(sizes.max()) if sizes.size else 0}); lower min_cluster_points or eps_m"
        )
    if pick == "largest":
        return int(candidates[np.argmax(sizes[candidates])])
    members = [np.flatnonzero(labels == k) for k in candidates]
    # A bar, a post or a rail in front of the part is not the part while a cluster at
    # least twice as broad is there to take instead.
    breadth = np.array([_breadth(cloud, idx) for idx in members])
    keep = (breadth >= SLENDER_M) | (breadth >= 0.5 * breadth.max())
    candidates = candidates[keep]
    members = [m for m, k in zip(members, keep, strict=True) if k]
    # Closest: a low percentile of the range, robust to a few stray points.
    c, (X, Y, Z) = cloud.camera_center, cloud.xyz
    near = []
    for idx in members:
        d2 = np.square(np.take(X, idx) - c[0])
        d2 += np.square(np.take(Y, idx) - c[1])
        d2 += np.square(np.take(Z, idx) - c[2])
        near.append(float(np.percentile(np.sqrt(d2), 5.0)))
    return int(candidates[int(np.argmin(near))])


SLENDER_M = 0.2
"""A cluster whose breadth (:func:`_breadth`) is below this is slender [m]: a rail, a
post or a bar seen across the view rather than a part to scan — passed over when
another cluster is at least twice as broad."""

_BREADTH_SAMPLE = 20_000
"""Points of a cluster its breadth is estimated from (an even subsample)."""


def _breadth(cloud: PixelCloud, idx: NDArray[np.intp]) -> float:
    """Extent [m] of the points ``idx`` of ``cloud`` across their longest direction: the
    2nd-98th percentile range along the second principal axis."""
    step = max(1, idx.size // _BREADTH_SAMPLE)
    P = np.stack([np.take(c, idx[::step]) for c in cloud.xyz], axis=1)
    if P.shape[0] < 3:
        return 0.0
    P = P - P.mean(axis=0)
    _, vecs = np.linalg.eigh(P.T @ P)
    lo, hi = np.percentile(P @ vecs[:, 1], [2.0, 98.0])
    return float(hi - lo)


def _joined(
    cloud: PixelCloud, labels: NDArray[np.int32], sizes: NDArray[np.int64], label: int
) -> NDArray[np.bool_]:
    """The points of cluster ``label`` and of every big cluster that continues its
    surface across a shadow (:func:`backend.perception.continuation.continues`)."""
    mask: NDArray[np.bool_] = np.asarray(labels == label)
    if not JOIN_SHADOWED:
        return mask
    part = np.stack([c[mask] for c in cloud.xyz], axis=1)
    for k in np.flatnonzero(sizes >= JOIN_MIN_POINTS):
        if k == label:
            continue
        other = np.asarray(labels == k)
        pts = np.stack([c[other] for c in cloud.xyz], axis=1)
        if continues(part, pts) and shadowed(part, pts, lambda p: _depth_at(cloud, p)):
            mask |= other
    return mask


def _depth_at(cloud: PixelCloud, points: F64) -> tuple[F64, F64]:
    """Depth (K,) of base-frame points along the optical axis and the cloud's measured
    depth (K,) at their pixels (NaN outside the image or where it has none) [m]."""
    T = cloud.T_base_camera
    own = (points - T[:3, 3]) @ T[:3, 2]
    uv = np.rint(project_to_pixels(cloud, points)).astype(np.int64)
    H, W = cloud.shape
    ok = (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H) & (own > 0)
    seen = np.full(points.shape[0], np.nan)
    idx = cloud.index[uv[ok, 1], uv[ok, 0]]
    seen[np.flatnonzero(ok)[idx >= 0]] = cloud.depth[idx[idx >= 0]]
    return own, seen


JOIN_SHADOWED = True
"""Join to the part the clusters that continue its surface (a part cut by a shadow)."""

JOIN_MIN_POINTS = 500
"""Clusters smaller than this are not judged for a join."""


def _result(
    cloud: PixelCloud,
    labels: NDArray[np.int32],
    sizes: NDArray[np.int64],
    label: int,
    *,
    join: bool = True,
) -> LocateResult:
    mask = _joined(cloud, labels, sizes, label) if join else np.asarray(labels == label)
    # The pixels of the part through the index image (-1, no point, reads False).
    img = np.take(np.append(mask, False), cloud.index)
    return LocateResult(mask, labels, label, sizes, img)


REGION_SHARE = 0.25
"""Share of the region's points a cluster must hold to be taken as the part."""


def locate_large(
    cloud: PixelCloud,
    *,
    eps_m: float = 0.03,
    min_points: int = 10,
    voxel_m: float = 0.01,
    min_cluster_points: int = 500,
    region: NDArray[np.bool_] | None = None,
) -> LocateResult:
    """The part as the DBSCAN cluster closest to the camera (part larger than the view).

    Slender clusters (breadth below :data:`SLENDER_M`: a rail, a post, a bar) are passed
    over while one at least twice as broad is big enough.

    Given the operator's region and a closest cluster with no point in it (a post or a
    support in front, beside the region drawn on the part): the closest of the clusters
    holding at least ``REGION_SHARE`` of the region's points, else the one holding most.

    Args:
        cloud: The capture's cloud (base frame).
        eps_m: DBSCAN radius [m]; objects closer than this to the part merge with it.
        min_points: DBSCAN core count (voxels).
        voxel_m: Voxel edge for the downsampled clustering [m].
        min_cluster_points: Clusters with fewer points are ignored (reflections).
        region: (H, W) the operator's region, or None.

    Raises:
        LocateError: if no cluster is big enough.
    """
    labels = _cluster_xyz(cloud.xyz, eps_m, min_points, voxel_m)
    sizes = _cluster_stats(labels)
    closest = _choose(cloud, labels, sizes, "closest", min_cluster_points)
    if region is not None:
        idx = cloud.index[np.asarray(region, dtype=bool)]
        lab = labels[idx[idx >= 0]]
        counts = np.bincount(lab[lab >= 0], minlength=sizes.size)
        ok = (sizes >= min_cluster_points) & (counts > 0)
        if ok.any() and counts[closest] == 0:
            # the closest of the clusters holding a good share of the region's points;
            # failing that, the one holding most of them
            big = ok & (counts >= REGION_SHARE * counts[ok].sum())
            if big.any():
                masked = np.where(big, sizes, 0)
                return _result(cloud, labels, sizes, _choose(cloud, labels, masked, "closest", 1))
            return _result(cloud, labels, sizes, int(np.argmax(counts * ok)))
    return _result(cloud, labels, sizes, closest)


def ssim_change_mask(
    rgb_empty: NDArray[np.uint8],
    rgb: NDArray[np.uint8],
    *,
    threshold: float = 0.5,
    min_area_px: int = 200,
) -> NDArray[np.bool_]:
    """Filled regions where ``rgb`` differs structurally from the empty-cell image.

    Args:
        rgb_empty: (H, W, 3) calibration image of the cell without the part.
        rgb: (H, W, 3) image with the part.
        threshold: Pixels with SSIM below this are "changed".
        min_area_px: Contours enclosing less area are discarded.

    Returns:
        (H, W) mask of the filled contour regions.
    """
    import cv2
    from skimage.metrics import structural_similarity

    if rgb_empty.shape != rgb.shape:
        raise LocateError(
            f"calibration image {rgb_empty.shape} and capture {rgb.shape} differ in size"
        )
    g0 = cv2.cvtColor(np.ascontiguousarray(rgb_empty), cv2.COLOR_RGB2GRAY)
    g1 = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)
    _, smap = structural_similarity(g0, g1, full=True, data_range=255)  # type: ignore[no-untyped-call]
    binary = (smap < threshold).astype(np.uint8)
    binary = cv2.morphologyEx(binary, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    keep = [c for c in contours if cv2.contourArea(c) >= min_area_px]
    filled = np.zeros(binary.shape, dtype=np.uint8)
    if keep:
        cv2.drawContours(filled, keep, -1, color=1, thickness=cv2.FILLED)
    return filled.astype(bool)


def locate_small(
    cloud: PixelCloud,
    rgb: NDArray[np.uint8],
    rgb_empty: NDArray[np.uint8],
    *,
    pick: Literal["closest", "largest"] = "largest",
    threshold: float = 0.5,
    eps_m: float = 0.02,
    min_points: int = 10,
    voxel_m: float = 0.005,
    min_cluster_points: int = 200,
) -> LocateResult:
    """The part by SSIM change detection against the empty cell, then DBSCAN.

    Args:
        cloud: The capture's cloud.
        rgb: (H, W, 3) the capture's colour image.
        rgb_empty: (H, W, 3) calibration image of the empty cell, same camera pose.
        pick: Keep the largest or the closest cluster of the changed region.
        threshold: SSIM threshold of the change map.
        eps_m: DBSCAN radius [m].
        min_points: DBSCAN core count (voxels).
        voxel_m: Voxel edge [m].
        min_cluster_points: Smaller clusters are ignored.

    Raises:
        LocateError: if nothing changed or no cluster is big enough.
    """
    region = ssim_change_mask(rgb_empty, rgb, threshold=threshold)
    if not region.any():
        raise LocateError("the SSIM change map is empty: the image equals the empty cell")
    inside = cloud.in_mask(region)
    if not inside.any():
        raise LocateError("the changed image region has no valid depth")
    sub = np.nonzero(inside)[0]
    sub_labels = cluster_points(
        cloud.points[sub], eps_m=eps_m, min_points=min_points, voxel_m=voxel_m
    )
    labels = np.full(len(cloud), -1, dtype=np.int32)
    labels[sub] = sub_labels
    sizes = _cluster_stats(labels)
    chosen = _choose(cloud, labels, sizes, pick, min_cluster_points)
    return _result(cloud, labels, sizes, chosen, join=False)
