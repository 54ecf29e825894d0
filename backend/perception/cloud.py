"""Back-projection of a depth image to a point cloud that remembers its pixels.

Dropped depth pixels break the image structure of a plain point cloud; the thesis
restores it with a proxy hash q = u + v·x_max (Eq. 4.1a). Here every point keeps its
pixel ``(u, v)`` and the cloud keeps the inverse map ``index[v, u]``, which serves the
same purpose without the 255³ limit of the RGB hash.

Pixel convention (OpenCV): pixel ``(u, v)`` has its centre at image coordinates
``(u, v)``; the ray through it in the optical camera frame is
``((u - cx) / fx, (v - cy) / fy, 1)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from backend.core.arrays import F64, I32

from .capture import Capture
from .errors import PerceptionError

MIN_DEPTH_M = 0.3
"""D415 minimum range [m] (SPEC §4): anything closer is not trusted."""


@dataclass(frozen=True)
class PixelCloud:
    """Points of one depth image, each tagged with the pixel it came from.

    Attributes:
        points: (N, 3) positions in the robot base frame [m].
        pixels: (N, 2) int32 pixel coordinates ``(u, v)`` (column, row).
        depth: (N,) depth along the optical axis [m].
        index: (H, W) int32 point index of each pixel; -1 where the pixel has no point.
        K: (3, 3) camera matrix [px].
        T_base_camera: (4, 4) camera pose in the base frame.
        ray_error_m: Bound on the distance of any point from the camera ray through
            its pixel [m]; rounding for a back-projected cloud, inf when unknown.
    """

    points: F64
    pixels: I32
    depth: F64
    index: I32
    K: F64
    T_base_camera: F64
    ray_error_m: float = float("inf")

    def __len__(self) -> int:
        return int(self.points.shape[0])

    @property
    def shape(self) -> tuple[int, int]:
        """Image size ``(H, W)`` [px]."""
        return (int(self.index.shape[0]), int(self.index.shape[1]))

    @cached_property
    def xyz(self) -> F64:
        """(3, N) the points' coordinates as contiguous rows x, y, z [m], base frame.

        Made once per cloud: gathers and arithmetic on one coordinate at a time are
        several times cheaper on rows than on the columns of ``points``.
        """
        out = np.ascontiguousarray(self.points.T)
        out.flags.writeable = False
        return out

    @property
    def camera_center(self) -> F64:
        """(3,) optical centre in the base frame [m]."""
        return np.asarray(self.T_base_camera[:3, 3], dtype=np.float64)

    def keys(self) -> NDArray[np.int64]:
        """(N,) proxy hash q = u + v·x_max of every point (thesis Eq. 4.1a)."""
        return self.pixels[:, 0].astype(np.int64) + self.pixels[:, 1].astype(np.int64) * int(
            self.index.shape[1]
        )

    def subset(self, keep: ArrayLike) -> PixelCloud:
        """The points selected by ``keep`` ((N,) bool or integer indices), index rebuilt."""
        sel = np.asarray(keep)
        if sel.dtype == bool and sel.shape != (len(self),):
            raise PerceptionError(f"mask must have shape ({len(self)},), got {sel.shape}")
        pts, pix, dep = self.points[sel], self.pixels[sel], self.depth[sel]
        index = np.full(self.index.shape, -1, dtype=np.int32)
        index[pix[:, 1], pix[:, 0]] = np.arange(pts.shape[0], dtype=np.int32)
        return PixelCloud(pts, pix, dep, index, self.K, self.T_base_camera, self.ray_error_m)

    def in_mask(self, mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """(N,) True for points whose pixel is set in the (H, W) image ``mask``."""
        m = np.asarray(mask, dtype=bool)
        if m.shape != self.index.shape:
            raise PerceptionError(f"image mask must have shape {self.index.shape}, got {m.shape}")
        # One gather by flat pixel index: several times cheaper than indexing by
        # (row, column) pairs.
        return np.take(m.ravel(), self.keys())


def backproject(
    depth_m: ArrayLike,
    K: ArrayLike,
    T_base_camera: ArrayLike,
    *,
    min_depth_m: float = MIN_DEPTH_M,
    max_depth_m: float = np.inf,
    mask: NDArray[np.bool_] | None = None,
) -> PixelCloud:
    """Back-project valid depth pixels to base-frame points.

    Args:
        depth_m: (H, W) depth along the optical axis [m]; 0 (or NaN) = no data.
        K: (3, 3) camera matrix [px].
        T_base_camera: (4, 4) pose of the optical camera frame in the base frame.
        min_depth_m: Depths below this are dropped [m].
        max_depth_m: Depths above this are dropped [m].
        mask: Optional (H, W) bool image; only pixels set here become points.

    Returns:
        The cloud with every point's pixel.
    """
    Z = np.asarray(depth_m)
    if Z.ndim != 2:
        raise PerceptionError(f"depth image must be (H, W), got shape {Z.shape}")
    if not np.issubdtype(Z.dtype, np.floating):
        Z = Z.astype(np.float64)
    Km = np.asarray(K, dtype=np.float64)
    T = np.asarray(T_base_camera, dtype=np.float64)
    H, W = Z.shape
    # Thresholds compared in float64 (a float32 image would otherwise round them).
    lo, hi = np.float64(min_depth_m), np.float64(max_depth_m)
    valid = np.isfinite(Z) & (lo <= Z) & (hi >= Z)
    if mask is not None:
        if mask.shape != Z.shape:
            raise PerceptionError(f"mask must have shape {Z.shape}, got {mask.shape}")
        valid &= mask
    flat = np.flatnonzero(valid)
    z = Z[valid].astype(np.float64)
    # Rows of the points from the count per image row (much cheaper than a division).
    per_row = np.count_nonzero(valid, axis=1)
    v = np.repeat(np.arange(H), per_row)
    u = flat - v * W
    # x = (u - cx - s·(v - cy)/fy)/fx · z and y = (v - cy)/fy · z, from per-column and
    # per-row tables (the same operations, so the same bits, as the per-pixel formula).
    fx, fy, cx, cy, skew = Km[0, 0], Km[1, 1], Km[0, 2], Km[1, 2], Km[0, 1]
    if skew == 0.0:
        x = np.take((np.arange(W) - cx) / fx, u) * z
    else:
        x = (np.take(np.arange(W) - cx, u) - np.take(skew * (np.arange(H) - cy) / fy, v)) / fx
        x *= z
    y = np.repeat((np.arange(H) - cy) / fy, per_row) * z
    # Written out rather than a (N, 3) @ (3, 3) matmul: a threaded BLAS call on a tall,
    # thin product is slower than three fused multiply-adds on a busy machine. Each
    # coordinate is made as a contiguous row, in reused buffers; the rows are kept as
    # the cloud's ``xyz``.
    R, t = T[:3, :3], T[:3, 3]
    xyz = np.empty((3, flat.size))
    tmp = np.empty(flat.size)
    for k in range(3):
        row = xyz[k]
        np.multiply(x, R[k, 0], out=row)
        row += np.multiply(y, R[k, 1], out=tmp)
        row += np.multiply(z, R[k, 2], out=tmp)
        row += t[k]
    points = np.ascontiguousarray(xyz.T)
    valid_flat = valid.ravel()
    index = np.where(valid_flat, np.cumsum(valid_flat, dtype=np.int32) - 1, np.int32(-1))
    pixels = np.stack([u.astype(np.int32), v.astype(np.int32)], axis=1)
    # A few roundings of metre-sized numbers per coordinate: ~1e-15 m; bound it far above.
    depth_max = float(z.max()) if z.size else 0.0
    cloud = PixelCloud(
        points=points,
        pixels=pixels,
        depth=z,
        index=index.reshape(H, W),
        K=Km,
        T_base_camera=T,
        ray_error_m=1e-9 * (1.0 + depth_max + float(np.abs(t).max())),
    )
    xyz.flags.writeable = False
    cloud.__dict__["xyz"] = xyz  # the cached property, already made
    return cloud


def cloud_from_capture(capture: Capture, **kwargs: float) -> PixelCloud:
    """:func:`backproject` of a capture's depth image (keyword options passed on)."""
    return backproject(capture.depth_m, capture.intrinsics.K, capture.T_base_camera, **kwargs)  # type: ignore[arg-type]


@dataclass(frozen=True)
class NormalEstimate:
    """Local plane fits over a disc of the surface.

    Attributes:
        normals: (M, 3) unit normals in the base frame, oriented toward the camera;
            NaN where fewer than ``min_points`` neighbours were found.
        centroids: (M, 3) centroid of the neighbours [m] (a denoised surface point).
        counts: (M,) number of neighbours used.
    """

    normals: F64
    centroids: F64
    counts: NDArray[np.int64]


def estimate_normals(
    cloud: PixelCloud,
    radius_m: float,
    indices: ArrayLike | None = None,
    **kwargs: int,
) -> NormalEstimate:
    """Normals at cloud points: :func:`estimate_normals_at` of ``cloud.points[indices]``."""
    idx = np.arange(len(cloud)) if indices is None else np.asarray(indices, dtype=np.int64)
    return estimate_normals_at(cloud, cloud.points[idx], radius_m, **kwargs)


def project_to_pixels(cloud: PixelCloud, points: ArrayLike) -> F64:
    """(M, 2) pixel coordinates ``(u, v)`` of base-frame points (M, 3) in the cloud's camera."""
    P = np.asarray(points, dtype=np.float64)
    T = cloud.T_base_camera
    p_cam = (P - T[:3, 3]) @ T[:3, :3]
    uvw = p_cam @ cloud.K.T
    return uvw[:, :2] / uvw[:, 2:3]


def estimate_normals_at(
    cloud: PixelCloud,
    points: ArrayLike,
    radius_m: float,
    *,
    samples: int = 17,
    min_points: int = 6,
    chunk: int = 256,
) -> NormalEstimate:
    """Normals by PCA of the cloud points within ``radius_m`` of each query point.

    The neighbours are gathered on the pixel grid: around a query at depth Z the
    disc of radius r covers about r·f/Z pixels, sampled by a ``samples × samples``
    grid scaled to that window around the query's projection, and only points within
    ``radius_m`` in 3D are kept (so neighbours across a depth discontinuity fall out).
    With ``radius_m`` half the probe aperture this is the smoothing over the aperture
    that SPEC §5.3 asks for. The query need not be a cloud point (interpolated
    waypoints are not).

    Args:
        cloud: The cloud.
        points: (M, 3) query points in the base frame [m].
        radius_m: Neighbourhood radius on the surface [m].
        samples: Grid samples per window side.
        min_points: Fewer neighbours than this gives a NaN normal.
        chunk: Queries processed at once (bounds memory).

    Returns:
        Normals oriented toward the camera, neighbourhood centroids and counts.
    """
    if radius_m <= 0:
        raise PerceptionError(f"normal radius must be > 0 m, got {radius_m}")
    Q = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    H, W = cloud.shape
    f = 0.5 * (cloud.K[0, 0] + cloud.K[1, 1])
    grid = np.linspace(-1.0, 1.0, samples)
    M = Q.shape[0]
    normals = np.full((M, 3), np.nan)
    centroids = np.full((M, 3), np.nan)
    counts = np.zeros(M, dtype=np.int64)
    if M == 0 or len(cloud) == 0:
        return NormalEstimate(normals, centroids, counts)
    c_cam = cloud.camera_center
    r2 = radius_m * radius_m
    T = cloud.T_base_camera
    S = samples * samples
    # All queries' sample columns and rows at once: the grid is the product of S
    # columns and S rows around each query's projection.
    z = np.maximum((Q - T[:3, 3]) @ T[:3, 2], 1e-6)
    uv = project_to_pixels(cloud, Q)
    half = np.ceil(radius_m * f / z)[:, None]
    uu = np.clip(np.rint(uv[:, 0, None] + grid * half), 0, W - 1).astype(np.intp)
    vv = np.clip(np.rint(uv[:, 1, None] + grid * half), 0, H - 1).astype(np.intp)
    # A window smaller than the grid (or clipped at the image border) samples a pixel
    # more than once; each is counted once. Sample columns (rows) are sorted, so a
    # repeat equals its predecessor, and a pixel repeats iff its column or row does.
    new_u = np.ones(uu.shape, dtype=bool)
    new_u[:, 1:] = uu[:, 1:] != uu[:, :-1]
    new_v = np.ones(vv.shape, dtype=bool)
    new_v[:, 1:] = vv[:, 1:] != vv[:, :-1]
    repeats = np.asarray(~(new_u.all(axis=1) & new_v.all(axis=1)))
    vvW = vv * W
    index = cloud.index.ravel()
    # Coordinates as separate contiguous rows: three 1-D gathers and (m, S) arithmetic
    # are several times cheaper than gathering and reducing (m, S, 3) blocks.
    X, Y, Z = cloud.xyz
    flat = np.empty((chunk, samples, samples), dtype=np.intp)
    C = np.empty((M, 3, 3))  # scatter matrices about the centroids
    mean = np.empty((M, 3))  # centroid offsets from the queries
    for s in range(0, M, chunk):
        e = min(s + chunk, M)
        m = e - s
        fl = flat[:m]
        np.add(vvW[s:e, :, None], uu[s:e, None, :], out=fl)
        nb = np.take(index, fl.reshape(m, S))  # (m, S) neighbour indices, -1 = none
        # -1 gathers the last point; those samples are masked out below.
        dx = np.take(X, nb)
        dx -= Q[s:e, 0, None]
        dy = np.take(Y, nb)
        dy -= Q[s:e, 1, None]
        dz = np.take(Z, nb)
        dz -= Q[s:e, 2, None]
        d2 = dx * dx
        d2 += dy * dy
        d2 += dz * dz
        w = d2 <= r2
        w &= nb >= 0
        if repeats[s:e].any():
            w &= (new_v[s:e, :, None] & new_u[s:e, None, :]).reshape(m, S)
        n = np.count_nonzero(w, axis=1)
        counts[s:e] = n
        # Moments about the query point (small numbers, no cancellation): the
        # centroid offset S1/n and the scatter S2 - n·mean·meanᵀ about the centroid.
        dx *= w
        dy *= w
        dz *= w
        mc = mean[s:e]
        mc[:, 0], mc[:, 1], mc[:, 2] = dx.sum(axis=1), dy.sum(axis=1), dz.sum(axis=1)
        mc /= np.maximum(n, 1)[:, None]
        Cc = C[s:e]
        Cc[:, 0, 0] = np.einsum("ms,ms->m", dx, dx)
        Cc[:, 1, 1] = np.einsum("ms,ms->m", dy, dy)
        Cc[:, 2, 2] = np.einsum("ms,ms->m", dz, dz)
        Cc[:, 0, 1] = Cc[:, 1, 0] = np.einsum("ms,ms->m", dx, dy)
        Cc[:, 0, 2] = Cc[:, 2, 0] = np.einsum("ms,ms->m", dx, dz)
        Cc[:, 1, 2] = Cc[:, 2, 1] = np.einsum("ms,ms->m", dy, dz)
        Cc -= n[:, None, None] * mc[:, :, None] * mc[:, None, :]
    nrm = _smallest_eigenvector(C)
    flip = np.einsum("mk,mk->m", nrm, c_cam - Q) < 0
    nrm[flip] *= -1.0
    ok = counts >= min_points
    normals[ok] = nrm[ok]
    centroids[ok] = (Q + mean)[ok]
    return NormalEstimate(normals, centroids, counts)


def _smallest_eigenvector(C: F64, *, gap: float = 1e-4) -> F64:
    """(M, 3) unit eigenvectors of the smallest eigenvalue of symmetric (M, 3, 3) C.

    Closed form (the trigonometric solution of the characteristic cubic, then the
    largest cross product of two rows of C - λ·I), several times cheaper than a
    batched ``eigh``; matrices whose two smallest eigenvalues are closer than
    ``gap`` times the largest, where that direction is ill-conditioned, go to
    ``eigh``. Either way the vector agrees with ``eigh``'s up to sign and ~1e-12.
    """
    c00, c11, c22 = C[:, 0, 0], C[:, 1, 1], C[:, 2, 2]
    c01, c02, c12 = C[:, 0, 1], C[:, 0, 2], C[:, 1, 2]
    q = (c00 + c11 + c22) / 3.0
    a, b, c = c00 - q, c11 - q, c22 - q
    p = np.sqrt((a * a + b * b + c * c + 2.0 * (c01 * c01 + c02 * c02 + c12 * c12)) / 6.0)
    ps = np.where(p > 0, p, 1.0)
    a, b, c, d, e, f = a / ps, b / ps, c / ps, c01 / ps, c02 / ps, c12 / ps
    half_det = 0.5 * (a * (b * c - f * f) - d * (d * c - f * e) + e * (d * f - b * e))
    phi = np.arccos(np.clip(half_det, -1.0, 1.0)) / 3.0
    l_max = q + 2.0 * p * np.cos(phi)
    l_min = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    l_mid = 3.0 * q - l_max - l_min
    r0 = np.stack([c00 - l_min, c01, c02], axis=1)
    r1 = np.stack([c01, c11 - l_min, c12], axis=1)
    r2 = np.stack([c02, c12, c22 - l_min], axis=1)
    cand = np.stack([np.cross(r0, r1), np.cross(r0, r2), np.cross(r1, r2)], axis=1)
    norm2 = np.einsum("mck,mck->mc", cand, cand)
    pick = np.argmax(norm2, axis=1)
    rows = np.arange(C.shape[0])
    with np.errstate(invalid="ignore", divide="ignore"):
        v = cand[rows, pick] / np.sqrt(norm2[rows, pick])[:, None]
    bad = ~(l_mid - l_min > gap * np.abs(l_max)) | ~np.isfinite(v).all(axis=1)
    if bad.any():
        v[bad] = np.linalg.eigh(C[bad])[1][:, :, 0]
    return np.asarray(v)
