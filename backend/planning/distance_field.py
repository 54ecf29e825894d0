"""Distance field of a point cloud: lower and upper bounds on a voxel grid.

Owns :class:`DistanceField` and :func:`build_distance_field`, the first stage of the
collision checker (:mod:`backend.planning.collision`): a voxel grid holding, near the
cloud, the exact distance from each voxel centre to the nearest cloud point and elsewhere
bounds from ``scipy.ndimage.distance_transform_edt``. The distance to a point set is
1-Lipschitz (``d(x) ≥ d(c) − |x − c|``), so a voxel centre's bounds bound every point of
space.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.ndimage import distance_transform_edt
from scipy.spatial import cKDTree

from backend.core.arrays import F64

from .errors import PlanInputError

SQRT3_2 = float(np.sqrt(3.0) / 2.0)
"""Half the diagonal of a unit cube."""
WORKERS = 1
"""Threads of the k-d tree queries (1: the batches are small and the cores shared)."""


@dataclass(frozen=True)
class DistanceField:
    """Bounds of the distance to a point set, on a voxel grid.

    Attributes:
        origin: (3,) corner of voxel (0, 0, 0) in the base frame [m].
        voxel_m: Voxel edge [m].
        lower: (nx, ny, nz) lower bound of the distance from each voxel centre to the
            point set [m] (exact within ``band_m`` of it).
        upper: (nx, ny, nz) upper bound of the same distance [m].
        lo: (3,) lower corner of the points' bounding box [m].
        hi: (3,) upper corner of the points' bounding box [m].
        band_m: Voxel centres this close to the points hold exact distances [m].
    """

    origin: F64
    voxel_m: float
    lower: NDArray[np.float32]
    upper: NDArray[np.float32]
    lo: F64
    hi: F64
    band_m: float = 0.0

    @property
    def dist(self) -> NDArray[np.float32]:
        """(nx, ny, nz) the lower bound [m] (an alias of ``lower``)."""
        return self.lower

    def bounds(self, x: F64) -> tuple[F64, F64]:
        """Lower and upper bounds (...,) of the distance [m] from points (..., 3) to the set.

        ``lower(c) − |x − c|`` and ``upper(c) + |x − c|`` for the voxel centre c of x
        (the nearest boundary voxel outside the grid; the distance is 1-Lipschitz, so any
        c gives valid bounds); the lower bound never below the distance to the points'
        bounding box.

        Args:
            x: (..., 3) points in the base frame [m].
        """
        h = self.voxel_m
        shape = self.lower.shape
        f = (x - self.origin) * (1.0 / h)
        g = np.clip(f, 0.0, np.array(shape, dtype=np.float64) - 1e-9)
        ijk = g.astype(np.int64)  # floor: g >= 0
        # any voxel centre c bounds the distance at x (Lipschitz); outside the grid c is
        # the nearest boundary voxel's
        o = f - ijk - 0.5
        off = np.sqrt(np.einsum("...i,...i->...", o, o)) * h
        flat = (ijk[..., 0] * shape[1] + ijk[..., 1]) * shape[2] + ijk[..., 2]
        lb = self.lower.ravel()[flat] - off
        ub = self.upper.ravel()[flat] + off
        e = np.maximum(np.maximum(self.lo - x, x - self.hi), 0.0)
        box = np.sqrt(np.einsum("...i,...i->...", e, e))
        return np.maximum(lb, box), ub

    def lower_bound(self, x: F64) -> F64:
        """(...,) a lower bound of the distance [m] from points (..., 3) to the point set."""
        return self.bounds(x)[0]

    def upper_bound(self, x: F64) -> F64:
        """(...,) an upper bound of the distance [m] from points (..., 3) to the point set."""
        return self.bounds(x)[1]


def build_distance_field(
    points: ArrayLike,
    *,
    voxel_m: float = 0.01,
    pad_m: float = 0.15,
    band_m: float = 0.0,
    tree: cKDTree | None = None,
) -> DistanceField:
    """Distance field of a point set (N, 3) on a grid covering its box plus ``pad_m``.

    Voxel centres within ``band_m`` (by the voxel EDT) get their exact distance to the
    points from a k-d tree; elsewhere the EDT between occupied voxel centres ± the
    half-diagonal bounds it.

    Args:
        points: (N, 3) the point set in the base frame [m].
        voxel_m: Voxel edge [m].
        pad_m: Margin of the grid around the points' bounding box [m].
        band_m: Voxel centres this close to the points hold exact distances [m].
        tree: A k-d tree of ``points`` (built when not given).

    Raises:
        PlanInputError: when the point set is empty.
    """
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if P.shape[0] == 0:
        raise PlanInputError("the environment cloud is empty", field="cloud")
    lo, hi = P.min(axis=0), P.max(axis=0)
    origin = lo - pad_m
    shape = np.ceil((hi + pad_m - origin) / voxel_m).astype(int) + 1
    occ = np.zeros(tuple(shape), dtype=bool)
    ijk = np.floor((P - origin) / voxel_m).astype(np.int64)
    occ[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = True
    edt = distance_transform_edt(~occ, sampling=voxel_m).astype(np.float32)
    slack = np.float32(SQRT3_2 * voxel_m)
    lower = np.maximum(edt - slack, 0.0)
    upper = edt + slack
    if band_m > 0:
        near = np.nonzero((edt <= band_m).ravel())[0]
        centres = origin + (np.stack(np.unravel_index(near, edt.shape), axis=1) + 0.5) * voxel_m
        t = tree if tree is not None else cKDTree(P)
        d, _ = t.query(centres, k=1, distance_upper_bound=float(band_m + voxel_m), workers=WORKERS)
        d = np.minimum(d, upper.ravel()[near])
        lower.ravel()[near] = d
        upper.ravel()[near] = d
    return DistanceField(origin, voxel_m, lower, upper, lo, hi, float(band_m))
