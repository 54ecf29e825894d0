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

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .capture import Capture
from .errors import PerceptionError

F64 = NDArray[np.float64]
I32 = NDArray[np.int32]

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
    """

    points: F64
    pixels: I32
    depth: F64
    index: I32
    K: F64
    T_base_camera: F64

    def __len__(self) -> int:
        return int(self.points.shape[0])

    @property
    def shape(self) -> tuple[int, int]:
        """Image size ``(H, W)`` [px]."""
        return (int(self.index.shape[0]), int(self.index.shape[1]))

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
        return PixelCloud(pts, pix, dep, index, self.K, self.T_base_camera)

    def in_mask(self, mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """(N,) True for points whose pixel is set in the (H, W) image ``mask``."""
        m = np.asarray(mask, dtype=bool)
        if m.shape != self.index.shape:
            raise PerceptionError(f"image mask must have shape {self.index.shape}, got {m.shape}")
        return m[self.pixels[:, 1], self.pixels[:, 0]]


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
    Z = np.asarray(depth_m, dtype=np.float64)
    if Z.ndim != 2:
        raise PerceptionError(f"depth image must be (H, W), got shape {Z.shape}")
    Km = np.asarray(K, dtype=np.float64)
    T = np.asarray(T_base_camera, dtype=np.float64)
    valid = np.isfinite(Z) & (min_depth_m <= Z) & (max_depth_m >= Z)
    if mask is not None:
        if mask.shape != Z.shape:
            raise PerceptionError(f"mask must have shape {Z.shape}, got {mask.shape}")
        valid &= mask
    v, u = np.nonzero(valid)
    z = Z[v, u]
    x = (u - Km[0, 2] - Km[0, 1] * (v - Km[1, 2]) / Km[1, 1]) / Km[0, 0] * z
    y = (v - Km[1, 2]) / Km[1, 1] * z
    # Written out rather than a (N, 3) @ (3, 3) matmul: a threaded BLAS call on a tall,
    # thin product is slower than three fused multiply-adds on a busy machine.
    R, t = T[:3, :3], T[:3, 3]
    points = np.empty((v.size, 3))
    for k in range(3):
        points[:, k] = R[k, 0] * x + R[k, 1] * y + R[k, 2] * z + t[k]
    index = np.full(Z.shape, -1, dtype=np.int32)
    index[v, u] = np.arange(v.size, dtype=np.int32)
    return PixelCloud(
        points=points,
        pixels=np.stack([u, v], axis=1).astype(np.int32),
        depth=z,
        index=index,
        K=Km,
        T_base_camera=T,
    )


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
    chunk: int = 4096,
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
    gu, gv = (g.ravel() for g in np.meshgrid(grid, grid))
    M = Q.shape[0]
    normals = np.full((M, 3), np.nan)
    centroids = np.full((M, 3), np.nan)
    counts = np.zeros(M, dtype=np.int64)
    c_cam = cloud.camera_center
    r2 = radius_m * radius_m
    T = cloud.T_base_camera
    for s in range(0, M, chunk):
        p = Q[s : s + chunk]
        z = np.maximum((p - T[:3, 3]) @ T[:3, 2], 1e-6)
        uv = project_to_pixels(cloud, p)
        half = np.ceil(radius_m * f / z)[:, None]
        uu = np.clip(np.rint(uv[:, 0, None] + gu * half), 0, W - 1).astype(np.intp)
        vv = np.clip(np.rint(uv[:, 1, None] + gv * half), 0, H - 1).astype(np.intp)
        nb = cloud.index[vv, uu]  # (m, S) neighbour indices or -1
        P = cloud.points[np.maximum(nb, 0)]
        d = P - p[:, None, :]
        w = (nb >= 0) & (np.einsum("msk,msk->ms", d, d) <= r2)
        # A window smaller than the grid samples some pixels twice; count each once.
        key = np.where(w, nb, -1)
        order = np.argsort(key, axis=1)
        srt = np.take_along_axis(key, order, axis=1)
        rep = np.zeros_like(w)
        rep_sorted = np.concatenate(
            [np.zeros((srt.shape[0], 1), bool), srt[:, 1:] == srt[:, :-1]], axis=1
        )
        np.put_along_axis(rep, order, rep_sorted, axis=1)
        w &= ~rep
        n = w.sum(axis=1)
        wf = w.astype(np.float64)
        cen = np.einsum("ms,msk->mk", wf, P) / np.maximum(n, 1)[:, None]
        D = (P - cen[:, None, :]) * wf[..., None]
        C = np.einsum("msi,msj->mij", D, D)
        _, vecs = np.linalg.eigh(C)
        nrm = vecs[:, :, 0]
        flip = np.einsum("mk,mk->m", nrm, c_cam - p) < 0
        nrm[flip] *= -1.0
        ok = n >= min_points
        normals[s : s + p.shape[0]][ok] = nrm[ok]
        centroids[s : s + p.shape[0]][ok] = cen[ok]
        counts[s : s + p.shape[0]] = n
    return NormalEstimate(normals, centroids, counts)
