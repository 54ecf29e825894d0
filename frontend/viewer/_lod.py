"""Level of detail for display: what the browser draws, within a budget, of full-resolution data.

The server keeps the full capture cloud and the full twin; picking, A-scan look-ups and
exports use them. Only what is sent to the browser is reduced, because software WebGL
(and a weak GPU) spends its frame time per vertex: a full 1280 × 720 cloud plus a
200k-triangle twin costs seconds per frame there.

- A cloud keeps one point per cell of a voxel grid whose cell size is chosen so the count
  lands just under the budget: even density on the surface, unlike an image stride, which
  keeps near surfaces dense and far ones sparse. The extreme points along each axis are
  always kept, so the displayed cloud spans the full cloud's bounds.
- A mesh is decimated by quadric error (Garland–Heckbert, Open3D) to the triangle budget.
  Each display vertex remembers its nearest full-resolution vertex (``source``), so any
  per-vertex layer of the full mesh (C-scan, friction, the un-scanned highlight) is shown
  on the display mesh by indexing, never re-computed on the decimated geometry.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from backend.core.arrays import F64, I64

from .errors import ViewerError

VOXEL_ITERATIONS = 6
"""Most voxel sizes tried to land the kept count in [``VOXEL_FILL`` · budget, budget]."""

VOXEL_FILL = 0.9
"""Fraction of the point budget the voxel search is content with."""


def subsample_cloud(points: ArrayLike, *, max_points: int | None) -> I64:
    """Indices (M,) of at most ``max_points`` points of a cloud, spread evenly in space.

    Args:
        points: (N, 3) positions [m].
        max_points: Point budget; ``None`` keeps every point.

    Returns:
        Sorted indices into ``points`` (all of them when N ≤ budget). The minimum and
        maximum point along each axis are among them.

    Raises:
        ViewerError: when the budget is below 6 (the extreme points alone need 6).
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    n = len(p)
    if max_points is None or n <= max_points:
        return np.arange(n, dtype=np.int64)
    if max_points < 6:
        raise ViewerError(f"a cloud budget must be at least 6 points; got {max_points}")
    extremes = np.unique(np.concatenate([p.argmin(axis=0), p.argmax(axis=0)]))
    budget = max_points - len(extremes)
    lo = p.min(axis=0)
    extent = np.maximum(p.max(axis=0) - lo, 1e-9)
    # A capture is a surface: the occupied cell count scales like (area / size²). Start from
    # the two largest extents and refine with that exponent.
    a, b = np.sort(extent)[1:]
    size = float(np.sqrt(a * b / budget))
    target = 0.5 * (1.0 + VOXEL_FILL) * budget
    best: I64 | None = None
    for _ in range(VOXEL_ITERATIONS):
        kept = _one_per_voxel(p, lo, extent, size)
        if len(kept) <= budget:
            if best is None or len(kept) > len(best):
                best = kept
            if len(kept) >= VOXEL_FILL * budget:
                break
        size *= float(np.sqrt(len(kept) / target))
    if best is None:  # the search overshot every time: thin the last grid evenly
        best = kept[np.linspace(0, len(kept) - 1, budget).astype(np.int64)]
    return np.union1d(best, extremes).astype(np.int64)


def _one_per_voxel(p: F64, lo: F64, extent: F64, size: float) -> I64:
    """Index of the first point in each occupied cell of a grid with ``size`` [m] cells."""
    dims = np.floor(extent / size).astype(np.int64) + 1
    if float(np.prod(dims.astype(np.float64))) > 2.0**62:
        raise ViewerError(f"voxel grid {dims.tolist()} too fine for 64-bit cell keys")
    ijk = np.minimum(np.floor((p - lo) / size).astype(np.int64), dims - 1)
    key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    _, first = np.unique(key, return_index=True)
    return np.sort(first).astype(np.int64)


@dataclass(frozen=True)
class DisplayMesh:
    """A mesh as drawn, tied back to the full-resolution mesh it shows.

    Attributes:
        vertices: (V', 3) display vertex positions [m], same frame as the full mesh.
        faces: (F', 3) vertex indices of the display triangles.
        source: (V',) index of the nearest full-resolution vertex of each display vertex;
            ``full_layer[source]`` is a per-vertex layer on the display mesh.
        full_faces: Triangle count of the full mesh.
    """

    vertices: F64
    faces: I64
    source: I64
    full_faces: int

    @property
    def is_full(self) -> bool:
        return len(self.faces) == self.full_faces and len(self.source) == len(self.vertices)

    def layer(self, values: ArrayLike) -> NDArray[np.generic]:
        """A per-vertex array (V, ...) of the full mesh as (V', ...) on the display mesh."""
        return np.asarray(values)[self.source]


def decimate_mesh(vertices: ArrayLike, faces: ArrayLike, *, max_faces: int | None) -> DisplayMesh:
    """The mesh reduced to at most ``max_faces`` triangles for display.

    Args:
        vertices: (V, 3) positions [m].
        faces: (F, 3) vertex indices.
        max_faces: Triangle budget; ``None`` (or F ≤ budget) keeps the mesh as it is.

    Raises:
        ViewerError: when the budget is below 1.
    """
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if max_faces is None or len(f) <= max_faces:
        return DisplayMesh(v, f, np.arange(len(v), dtype=np.int64), len(f))
    if max_faces < 1:
        raise ViewerError(f"a mesh budget must be at least 1 triangle; got {max_faces}")
    import open3d as o3d
    from scipy.spatial import cKDTree

    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(f))
    # A twin is an open patch: weight its rim so the outline (and the un-scanned border
    # drawn along it) survives decimation.
    low = mesh.simplify_quadric_decimation(int(max_faces), boundary_weight=10.0)
    dv = np.asarray(low.vertices, dtype=np.float64)
    df = np.asarray(low.triangles, dtype=np.int64).reshape(-1, 3)
    _, source = cKDTree(v).query(dv)
    return DisplayMesh(dv, df, np.asarray(source, dtype=np.int64), len(f))
