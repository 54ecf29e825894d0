"""Free-space carving from the capture's depth image: unseen space counts as occupied.

The cloud holds only the surface the camera saw. Along each camera ray the space in
front of the observed depth is known to be free; the space behind it (inside the part,
or hidden by it) is unknown and treated here as occupied. Past the image's edge the
surface is assumed to continue at the depth of the nearest border pixel. Pixels with no
depth (0: out of range, grazing, glare, shadow) are unknown; by default the surface is
assumed to continue across them too, at the depth of the nearest valid pixel (a port
hole is plugged at its rim's depth, the empty strip past a hull's edge is a wall at the
edge's depth). ``no_data_depth_m`` instead fixes the depth beyond which their rays are
occupied (``MIN_DEPTH_M``, 0.3 m: strictly "unknown is occupied past the minimum
range"; on ``hull_section`` station 0 that turns the empty strip right of the hull into
a wall at 0.3 m that the arm crosses in every configuration).

A ball (centre x, radius ρ) is tested in O(1): its centre is projected into the camera
(optical frame, z forward); every point of the ball lies within a pixel footprint of
half-width k (per image axis the exact projection of the ball's tangent cone,
``f·|tan(φ ± β) − x/z|`` with φ the centre's angle and ``sin β = ρ/|p|``, plus one pixel
for rounding) around the projection and has depth ``≤ z + ρ``, so with ``D_min`` the
minimum of the observed depth over that footprint (looked up in a pyramid of square
min-filtered depth images at half-widths 0, 1, 2, 3, 4, 5, 7, … growing by 25 % up to
``max_half_px``, the projection clamped to the image, the image extended by its
border pixels) the ball is free of occupied space when ``z + ρ < D_min``. A ball that
reaches the camera plane (z − ρ ≤ ``near_m``) or whose footprint is wider than the
pyramid uses the smallest depth of the whole image instead. Points behind the camera
plane are on no ray and are never occupied here (the cloud's distance field still
governs them).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.ndimage import distance_transform_edt, minimum_filter

from backend.perception.cloud import MIN_DEPTH_M, PixelCloud

from .errors import PlanInputError

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class FreeSpace:
    """Occupancy behind the observed depth image, as a min-filter pyramid.

    Attributes:
        R_base_camera: (3, 3) camera orientation in the base frame.
        t_base_camera: (3,) optical centre in the base frame [m].
        K: (3, 3) camera matrix [px].
        levels: (L, H, W) float32 depth images [m] (optical-axis depth), level j the
            minimum over the square window of half-width ``half_px[j]`` (border pixels
            repeated past the edge); no-data pixels hold ``no_data_depth_m``.
        half_px: (L,) window half-widths [px], increasing, ``half_px[0] = 0``.
        global_min_m: Smallest depth of the image (no-data pixels included) [m].
        near_m: Balls reaching this close to the camera plane use ``global_min_m`` [m].
    """

    R_base_camera: F64
    t_base_camera: F64
    K: F64
    levels: NDArray[np.float32]
    half_px: NDArray[np.int64]
    global_min_m: float
    near_m: float = 0.02

    @classmethod
    def from_depth(
        cls,
        depth_m: ArrayLike,
        K: ArrayLike,
        T_base_camera: ArrayLike,
        *,
        no_data_depth_m: float | None = None,
        min_depth_m: float = MIN_DEPTH_M,
        max_half_px: int = 256,
        growth: float = 1.25,
    ) -> FreeSpace:
        """Build from a depth image (H, W) [m] (0 = no data), its K and camera pose.

        Args:
            depth_m: Optical-axis depth per pixel [m]; 0 (or below ``min_depth_m``) is
                no data.
            K: (3, 3) camera matrix [px].
            T_base_camera: (4, 4) camera pose in the base frame.
            no_data_depth_m: Depth beyond which a no-data pixel's ray is occupied [m];
                ``None``: the depth of the nearest valid pixel (the surface continues
                across dropouts as it does past the image's edge); ``MIN_DEPTH_M``:
                every unseen ray is occupied past the minimum range; ``np.inf``:
                no-data rays are free.
            min_depth_m: Depths below this are no data [m].
            max_half_px: Largest footprint half-width in the pyramid [px].
            growth: Ratio of consecutive half-widths past 3 px (a footprint is
                over-estimated by up to this factor; fewer levels build faster).
        """
        D = np.asarray(depth_m, dtype=np.float32)
        if D.ndim != 2 or D.size == 0:
            raise PlanInputError("the depth image must be a non-empty (H, W) array", field="depth")
        valid = np.isfinite(D) & np.greater_equal(D, min_depth_m)
        if not valid.any():
            raise PlanInputError("the depth image has no valid pixel", field="depth")
        if no_data_depth_m is None:
            # the surface continues across a no-data region at its nearest seen depth
            idx = distance_transform_edt(~valid, return_distances=False, return_indices=True)
            D = D[idx[0], idx[1]]
        else:
            D = np.where(valid, D, np.float32(no_data_depth_m))
        halves = [0, 1, 2, 3]
        while halves[-1] < max_half_px:
            halves.append(min(int(np.ceil(halves[-1] * growth)), max_half_px))
        levels = [D.astype(np.float32)]
        for a, b in itertools.pairwise(halves):
            levels.append(minimum_filter(levels[-1], size=2 * (b - a) + 1, mode="nearest"))
        T = np.asarray(T_base_camera, dtype=np.float64)
        return cls(
            R_base_camera=T[:3, :3].copy(),
            t_base_camera=T[:3, 3].copy(),
            K=np.asarray(K, dtype=np.float64),
            levels=np.stack(levels),
            half_px=np.array(halves, dtype=np.int64),
            global_min_m=float(D.min()),
        )

    @classmethod
    def from_cloud(cls, cloud: PixelCloud, **kwargs: float | None) -> FreeSpace:
        """Build from a :class:`PixelCloud` (its dropped pixels are no data)."""
        H, W = cloud.shape
        D = np.zeros((H, W), dtype=np.float32)
        D[cloud.pixels[:, 1], cloud.pixels[:, 0]] = cloud.depth
        return cls.from_depth(D, cloud.K, cloud.T_base_camera, **kwargs)  # type: ignore[arg-type]

    @property
    def shape(self) -> tuple[int, int]:
        """Image size ``(H, W)`` [px]."""
        return (int(self.levels.shape[1]), int(self.levels.shape[2]))

    def hits(self, x: ArrayLike, radius: ArrayLike) -> NDArray[np.bool_]:
        """(...,) True where the ball (centre x (..., 3) [m] base frame, radius (...,) [m])
        may reach occupied space (conservative: False means certainly free of it)."""
        X = np.asarray(x, dtype=np.float64)
        shape = X.shape[:-1]
        rho = np.broadcast_to(np.asarray(radius, dtype=np.float64), shape).reshape(-1)
        p = (X.reshape(-1, 3) - self.t_base_camera) @ self.R_base_camera  # optical frame
        z = p[..., 2]
        far = z + rho
        out = far >= self.global_min_m
        front = (z - rho > self.near_m) & out
        if not front.any():
            return out.reshape(shape)
        pf, zf, rf = p[front], z[front], rho[front]
        K = self.K
        inv = 1.0 / zf
        u = K[0, 0] * pf[:, 0] * inv + K[0, 2]
        v = K[1, 1] * pf[:, 1] * inv + K[1, 2]
        # exact angular extent of the ball about each image axis: the projection of
        # the tangent cone, tan(φ ± β) with φ the centre's angle and sin β = ρ / |p|
        k = np.maximum(
            K[0, 0] * _half_extent(pf[:, 0], zf, rf), K[1, 1] * _half_extent(pf[:, 1], zf, rf)
        )
        k += 1.0  # the centre's pixel is rounded
        lvl = np.searchsorted(self.half_px, k)  # first half-width >= k
        H, W = self.shape
        ui = np.clip(np.rint(np.clip(u, -1.0, W)), 0, W - 1).astype(np.int64)
        vi = np.clip(np.rint(np.clip(v, -1.0, H)), 0, H - 1).astype(np.int64)
        inside = lvl < self.half_px.size
        dmin = np.full(zf.shape, self.global_min_m)
        dmin[inside] = self.levels[lvl[inside], vi[inside], ui[inside]]
        out[front] = zf + rf >= dmin
        return out.reshape(shape)


def _half_extent(a: F64, z: F64, rho: F64) -> F64:
    """Largest |tan(φ ± β) − a/z| [1]: the half-width, in normalised image units, of the
    projection onto one image axis of a ball at (a, z) (one axis and depth, z > ρ) of
    radius ρ, with φ = atan2(a, z), sin β = ρ / √(a² + z²)."""
    d = np.sqrt(a * a + z * z)
    phi = np.arctan2(a, z)
    beta = np.arcsin(np.minimum(rho / d, 1.0))
    t = a / z
    return np.asarray(np.maximum(np.tan(phi + beta) - t, t - np.tan(phi - beta)))
