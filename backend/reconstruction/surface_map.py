"""A 2D frame of a scanned surface patch, for C-scan and friction images in mm.

The scanned patch (probe positions) is projected orthogonally onto its best-fit plane;
the plane's x axis is the mean raster direction (the dominant travel direction), y the
line-to-line direction. For the gently curved parts scanned from one station this is
within a fraction of a percent of arc length (a 300 mm patch on a 1.2 m radius: 0.5 %).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from backend.core.arrays import F64

from .errors import ReconstructionError


@dataclass(frozen=True)
class SurfaceFrame:
    """A plane frame of a scanned patch.

    Attributes:
        T_base_map: Pose (4, 4) of the map frame in the base frame; z is the outward
            normal of the best-fit plane, x the mean travel direction.
    """

    T_base_map: F64

    def to_2d(self, points_base: ArrayLike) -> F64:
        """Map coordinates (N, 2) [m] of base-frame points (N, 3)."""
        p = np.asarray(points_base, dtype=np.float64).reshape(-1, 3)
        R, t = self.T_base_map[:3, :3], self.T_base_map[:3, 3]
        return np.asarray((p - t) @ R[:, :2], dtype=np.float64)

    def to_3d(self, points_2d: ArrayLike, height_m: float = 0.0) -> F64:
        """Base-frame points (N, 3) of map coordinates (N, 2) at a height along the normal."""
        ab = np.asarray(points_2d, dtype=np.float64).reshape(-1, 2)
        R, t = self.T_base_map[:3, :3], self.T_base_map[:3, 3]
        return np.asarray(t + ab @ R[:, :2].T + height_m * R[:, 2], dtype=np.float64)

    @property
    def normal_base(self) -> F64:
        """Outward plane normal (3,)."""
        return np.asarray(self.T_base_map[:3, 2], dtype=np.float64)


def fit_surface_frame(
    points_base: ArrayLike, travel_base: ArrayLike, outward_base: ArrayLike
) -> SurfaceFrame:
    """Best-fit plane frame of probe positions.

    Args:
        points_base: Probe positions (N, 3), N ≥ 3 [m].
        travel_base: Travel directions (M, 3) (e.g. tool x of the path); their mean,
            sign-aligned to the first, becomes the map x axis.
        outward_base: Any outward direction (3,) (e.g. minus the mean tool z) fixing the
            sign of the plane normal.

    Raises:
        ReconstructionError: Fewer than 3 points.
    """
    p = np.asarray(points_base, dtype=np.float64).reshape(-1, 3)
    if len(p) < 3:
        raise ReconstructionError(f"a surface frame needs at least 3 points, got {len(p)}")
    c = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - c, full_matrices=False)
    n = vt[2]
    if n @ np.asarray(outward_base, dtype=np.float64) < 0.0:
        n = -n
    d = np.asarray(travel_base, dtype=np.float64).reshape(-1, 3)
    d = d * np.sign(d @ d[0])[:, None]
    x = d.mean(axis=0)
    x = x - (x @ n) * n
    if np.linalg.norm(x) < 1e-9:
        x = vt[0]
    x /= np.linalg.norm(x)
    y = np.cross(n, x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, n])
    T[:3, 3] = c
    return SurfaceFrame(T)
