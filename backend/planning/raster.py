"""Raster path from the camera's own rasterisation (SPEC §5.3, thesis Fig. 4.5).

Every pixel row (or column) of the region is a raster line: its points lie on the
intersection of the surface with the plane through the camera centre and that row.
Lines are *reduced* (a line is kept only when the next one kept would be farther
than ``spacing_m``) and *padded* (interpolated lines where even the next line with
data is farther than ``spacing_m``), with all spacings measured in 3D on the
surface. Each line splits into segments where it leaves the region (holes) or jumps
in depth; segments are resampled at ``step_m`` along the surface, snake ordered,
and given tool poses: tool z = −outward normal (SPEC §3), tool x = the line's direction
in the tangent plane, in the line's canonical order. The travel direction alternates
between +x and −x along the snake, so a line change does not turn the tool about its
axis (SPEC §3 has x along the travel; for the linear-array CW probe only the axis of
travel matters, and keeping the sign saves a wrist turn of π at every line).

This module owns the result (:class:`RasterPath`) and :func:`raster_path`: resampling,
normals and tool poses; the lines come from :mod:`backend.planning.raster_lines`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import uniform_filter1d

from backend.core.arrays import F64
from backend.perception import PixelCloud, estimate_normals_at, project_to_pixels

from .errors import PlanInputError
from .raster_lines import Direction, _lines_from_region, select_lines


@dataclass(frozen=True)
class RasterPath:
    """Waypoints of a raster scan, in execution (snake) order.

    Attributes:
        points: (M, 3) waypoint positions on the surface, base frame [m].
        normals: (M, 3) outward unit normals (toward the camera), base frame.
        segment: (M,) segment id (0, 1, ... in order); the probe sweeps each segment.
        line: (M,) raster line id in order of the lines.
        interpolated: (M,) True for waypoints on padded (interpolated) lines.
        pixels: (M, 2) pixel coordinates ``(u, v)`` of the waypoints in the capture.
        T_base_tcp: (M, 4, 4) tool poses.
        line_keys: (L,) pixel row (or column) of each line; fractional when interpolated.
    """

    points: F64
    normals: F64
    segment: NDArray[np.int64]
    line: NDArray[np.int64]
    interpolated: NDArray[np.bool_]
    pixels: F64
    T_base_tcp: F64
    line_keys: F64

    def __len__(self) -> int:
        return int(self.points.shape[0])


TRAVEL_HALF_WINDOW = 3
"""Waypoints on each side whose step directions set a waypoint's tool x."""


def _resample(points: F64, step_m: float) -> F64:
    """Points at (at most) ``step_m`` along a smoothed polyline (n, 3), ends included."""
    n = points.shape[0]
    if n == 1:
        return points.copy()
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    spacing = float(np.median(seg)) if seg.size else step_m
    # Depth noise makes a raw polyline zig-zag and its length too long; smooth over
    # about half a step before measuring arc length.
    w = int(np.clip(round(0.5 * step_m / max(spacing, 1e-6)), 1, n)) | 1
    sm = uniform_filter1d(points, size=w, axis=0, mode="nearest") if w > 1 else points
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(sm, axis=0), axis=1))]
    length = s[-1]
    m = max(int(np.ceil(length / step_m)), 1) + 1 if length > 0 else 1
    t = np.linspace(0.0, length, m)
    return np.stack([np.interp(t, s, sm[:, k]) for k in range(3)], axis=1)


def tool_poses(points: F64, normals: F64, travel: F64) -> F64:
    """Tool poses (M, 4, 4): z = −normal, x = ``travel`` projected into the tangent plane.

    Args:
        points: (M, 3) tcp positions [m].
        normals: (M, 3) outward unit normals.
        travel: (M, 3) directions for tool x (need not be unit or tangent).
    """
    z = -normals / np.linalg.norm(normals, axis=1, keepdims=True)
    x = travel - np.einsum("mk,mk->m", travel, z)[:, None] * z
    nx = np.linalg.norm(x, axis=1)
    bad = nx < 1e-9
    if bad.any():  # travel along the normal: any tangent will do
        alt = np.where(np.abs(z[bad, 0:1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        x[bad] = alt - np.einsum("mk,mk->m", alt, z[bad])[:, None] * z[bad]
        nx[bad] = np.linalg.norm(x[bad], axis=1)
    x /= nx[:, None]
    y = np.cross(z, x)
    T = np.zeros((points.shape[0], 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3] = x, y, z, points
    T[:, 3, 3] = 1.0
    return T


def raster_path(
    cloud: PixelCloud,
    region: NDArray[np.bool_],
    *,
    direction: Direction = "rows",
    spacing_m: float = 0.020,
    step_m: float = 0.010,
    normal_radius_m: float = 0.0125,
    jump_m: float | None = None,
) -> RasterPath:
    """Raster waypoints over the region's surface.

    Args:
        cloud: The capture's cloud (base frame) with pixels.
        region: (H, W) bool selected pixels (ROI, optionally ∧ the located part).
        direction: Raster lines along pixel ``rows`` or ``cols``.
        spacing_m: Largest distance between adjacent lines on the surface [m]
            (probe aperture minus the overlap wanted).
        step_m: Largest waypoint step along a segment [m].
        normal_radius_m: Radius of the normal/plane fit (half the probe aperture) [m].
        jump_m: A step between neighbouring points of a line longer than this splits
            the segment (depth discontinuity) [m]; default ``spacing_m``.

    Returns:
        The path in snake order.

    Raises:
        PlanInputError: for non-positive options or a region without depth.
    """
    for name, val in (
        ("spacing_m", spacing_m),
        ("step_m", step_m),
        ("normal_radius_m", normal_radius_m),
    ):
        if not val > 0:
            raise PlanInputError(f"{name} must be > 0 m, got {val}", field=name)
    if direction not in ("rows", "cols"):
        raise PlanInputError(
            f"direction must be 'rows' or 'cols', got {direction!r}", field="direction"
        )
    lineset = _lines_from_region(cloud, region, direction, jump_m or spacing_m)
    kept = select_lines(lineset, spacing_m, region, direction)

    seg_pts: list[F64] = []
    seg_line: list[int] = []
    seg_interp: list[bool] = []
    for li, L in enumerate(kept):
        runs = [L.points[L.run == r] for r in np.unique(L.run)]
        if li % 2 == 1:
            runs = [r[::-1] for r in runs[::-1]]
        for r in runs:
            seg_pts.append(_resample(r, step_m))
            seg_line.append(li)
            seg_interp.append(L.interpolated)
    counts = np.array([p.shape[0] for p in seg_pts])
    P = np.concatenate(seg_pts, axis=0)
    seg = np.repeat(np.arange(counts.size), counts)
    est = estimate_normals_at(cloud, P, normal_radius_m)
    N, C = est.normals, est.centroids
    # Sparse data (a padded band of dropped pixels): widen the fit until it holds.
    radius = normal_radius_m
    while np.isnan(N[:, 0]).any() and radius < 8 * normal_radius_m:
        radius *= 2.0
        miss = np.isnan(N[:, 0])
        e2 = estimate_normals_at(cloud, P[miss], radius)
        N[miss], C[miss] = e2.normals, e2.centroids
    if np.isnan(N[:, 0]).any():
        # No surface data within 8 apertures: keep the waypoint on its line with the
        # normal toward the camera; the collision pre-check and sensors still apply.
        miss = np.isnan(N[:, 0])
        v = cloud.camera_center - P[miss]
        N[miss] = v / np.linalg.norm(v, axis=1, keepdims=True)
        C[miss] = P[miss]
    # Denoise: project each waypoint onto its aperture-sized plane fit.
    P = P - np.einsum("mk,mk->m", P - C, N)[:, None] * N
    line_of = np.repeat(np.array(seg_line), counts)
    travel = _travel_directions(P, seg, cloud, direction, line_of)
    # Tool x runs along the line in its canonical order (increasing column for rows,
    # increasing row for columns): on a snake turn the travel reverses, the tool does
    # not turn about its axis, so the next line is reached without a wrist turn.
    axis_dir = travel * np.where(line_of % 2 == 0, 1.0, -1.0)[:, None]
    return RasterPath(
        points=P,
        normals=N,
        segment=seg,
        line=np.repeat(np.array(seg_line, dtype=np.int64), counts),
        interpolated=np.repeat(np.array(seg_interp), counts),
        pixels=project_to_pixels(cloud, P),
        T_base_tcp=tool_poses(P, N, axis_dir),
        line_keys=np.array([L.key for L in kept]),
    )


def _travel_directions(
    P: F64, seg: NDArray[np.int64], cloud: PixelCloud, direction: Direction, line: NDArray[np.int64]
) -> F64:
    """(M, 3) travel direction: to the next waypoint of the segment (last: from the
    previous), averaged over ±``TRAVEL_HALF_WINDOW`` waypoints of the segment."""
    d = np.zeros_like(P)
    fwd = np.r_[seg[1:] == seg[:-1], False]
    bwd = np.r_[False, seg[1:] == seg[:-1]]
    d[:-1][fwd[:-1]] = (P[1:] - P[:-1])[fwd[:-1]]
    only_bwd = ~fwd & bwd
    d[only_bwd] = (P - np.roll(P, 1, axis=0))[only_bwd]
    single = ~fwd & ~bwd
    if single.any():  # one-point segment: along the image line, snake-signed
        axis = cloud.T_base_camera[:3, 0 if direction == "rows" else 1]
        sign = np.where(line[single] % 2 == 0, 1.0, -1.0)
        d[single] = sign[:, None] * axis
    # the mean direction over ±TRAVEL_HALF_WINDOW waypoints of the segment: the step
    # between two noisy points turns by degrees, the tool should not
    n = np.linalg.norm(d, axis=1, keepdims=True)
    u = np.divide(d, n, out=np.zeros_like(d), where=n > 0)
    C = np.vstack([np.zeros((1, 3)), np.cumsum(u, axis=0)])
    i = np.arange(P.shape[0])
    starts = np.r_[0, np.nonzero(seg[1:] != seg[:-1])[0] + 1]
    ends = np.r_[starts[1:], P.shape[0]] - 1
    which = np.repeat(np.arange(starts.size), np.diff(np.r_[starts, P.shape[0]]))
    lo = np.maximum(i - TRAVEL_HALF_WINDOW, starts[which])
    hi = np.minimum(i + TRAVEL_HALF_WINDOW, ends[which])
    mean = C[hi + 1] - C[lo]
    ok = np.linalg.norm(mean, axis=1) > 1e-9
    d[ok] = mean[ok]
    return d
