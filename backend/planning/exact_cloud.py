"""The cloud as the collision checker's exact stages measure it.

Owns :class:`ExactCloud`: the environment points within the arm's reach, voxelised at a
fine voxel (the voxel centres, with a k-d tree, find the points near a sphere; the
half-diagonal of a voxel is their slack) and grouped by voxel (the last stage measures to
the points themselves; the per-voxel means stand for the surface in the contact patch).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from backend.core.arrays import F64

from .distance_field import SQRT3_2


@dataclass(frozen=True)
class ExactCloud:
    """The environment cloud within reach, voxelised and grouped by voxel.

    Attributes:
        centres: (V, 3) centres of the occupied voxels, base frame [m].
        slack: Half-diagonal of a voxel [m]: no point is farther from its centre.
        points: (N, 3) the cloud's points, base frame [m], sorted by voxel.
        voxel_start: (V + 1,) first index in ``points`` of each voxel's points.
        voxel_mean: (V, 3) mean of each voxel's points [m].
        tree: k-d tree of ``centres``.
    """

    centres: F64
    slack: float
    points: F64
    voxel_start: NDArray[np.int64]
    voxel_mean: F64
    tree: cKDTree

    @classmethod
    def build(cls, env_points: ArrayLike, *, reach_m: float, voxel_m: float) -> ExactCloud:
        """From the environment cloud (N, 3) [m, base frame]: the points closer than
        ``reach_m`` [m] to the base, on voxels of edge ``voxel_m`` [m].

        With no point within reach the cloud is one far sentinel point (nothing can
        touch it).
        """
        P = np.asarray(env_points, dtype=np.float64).reshape(-1, 3)
        P = P[np.einsum("ij,ij->i", P, P) < reach_m * reach_m]
        if P.shape[0] == 0:
            P = np.array([[1e3, 1e3, 1e3]])  # nothing within reach: a far sentinel
        ijk = np.floor(P / voxel_m).astype(np.int64)
        base = ijk.min(axis=0)
        ijk -= base
        dims = ijk.max(axis=0) + 1
        occ = np.zeros(int(np.prod(dims)), dtype=bool)
        occ[(ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]] = True
        cell_ids = np.flatnonzero(occ)
        cells = np.stack(np.unravel_index(cell_ids, tuple(dims)), axis=1) + base
        centres = (cells + 0.5) * voxel_m
        # the cloud's own points grouped by voxel: the last stage measures to them
        key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
        order = np.argsort(key, kind="stable")
        points = P[order]
        bounds = np.searchsorted(key[order], np.r_[cell_ids, cell_ids[-1] + 1])
        voxel_start: NDArray[np.int64] = np.asarray(bounds, dtype=np.int64)
        voxel_mean = (
            np.add.reduceat(points, voxel_start[:-1], axis=0) / np.diff(voxel_start)[:, None]
        )
        return cls(
            centres=centres,
            slack=SQRT3_2 * voxel_m,
            points=points,
            voxel_start=voxel_start,
            voxel_mean=voxel_mean,
            tree=cKDTree(centres),
        )
