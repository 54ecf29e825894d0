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
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import uniform_filter1d
from scipy.spatial import cKDTree

from backend.perception.cloud import PixelCloud, estimate_normals_at, project_to_pixels

from .errors import PlanInputError

F64 = NDArray[np.float64]
Direction = Literal["rows", "cols"]


@dataclass
class _Line:
    """One raster line before resampling: runs of points ordered along the line."""

    key: float  # row v (or column u); fractional for interpolated lines
    points: F64  # (n, 3)
    along: F64  # (n,) pixel coordinate along the line (u for rows)
    run: NDArray[np.int64]  # (n,) run id; a run is one segment
    interpolated: bool = False
    _tree: cKDTree | None = field(default=None, repr=False)

    @property
    def tree(self) -> cKDTree:
        if self._tree is None:
            self._tree = cKDTree(self.points)
        return self._tree

    def run_bounds(self) -> tuple[NDArray[np.bool_], F64, F64]:
        """Per point: is it a run end; and the along-range of its run."""
        starts = np.r_[True, self.run[1:] != self.run[:-1]]
        ends = np.r_[self.run[1:] != self.run[:-1], True]
        rid = np.cumsum(starts) - 1
        lo = self.along[starts][rid]
        hi = self.along[ends][rid]
        return starts | ends, lo, hi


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


def _lines_from_region(
    cloud: PixelCloud, region: NDArray[np.bool_], direction: Direction, jump_m: float
) -> list[_Line]:
    sel = cloud.in_mask(region)
    idx = np.nonzero(sel)[0]
    if idx.size == 0:
        raise PlanInputError("the region has no valid depth pixel", field="roi")
    u, v = cloud.pixels[idx, 0], cloud.pixels[idx, 1]
    key, along = (v, u) if direction == "rows" else (u, v)
    order = np.lexsort((along, key))
    idx, key, along = idx[order], key[order], along[order]
    outside = np.cumsum(~region, axis=1 if direction == "rows" else 0)
    hole_count = outside[v[order], u[order]]
    pts = cloud.points[idx]
    same_line = key[1:] == key[:-1]
    jump = np.linalg.norm(pts[1:] - pts[:-1], axis=1) > jump_m
    leaves_region = hole_count[1:] != hole_count[:-1]
    new_run = np.r_[True, ~same_line | jump | leaves_region]
    run = np.cumsum(new_run) - 1
    cuts = np.nonzero(np.r_[True, ~same_line])[0]
    bounds = np.r_[cuts, idx.size]
    return [
        _Line(float(key[a]), pts[a:b], along[a:b].astype(np.float64), run[a:b])
        for a, b in itertools.pairwise(bounds)
    ]


def _directed_gap(A: _Line, B: _Line) -> tuple[float, NDArray[np.int64], NDArray[np.bool_]]:
    """Largest distance from A's points to line B over the part where they overlap.

    A point of A whose nearest B point ends a run of B and lies outside that run's
    along-range overhangs B (the region's boundary is slanted) and is not counted.
    Returns the gap [m] (inf without overlap), the nearest B index per A point and the
    overlap mask.
    """
    d, j = B.tree.query(A.points)
    end, lo, hi = B.run_bounds()
    overhang = end[j] & ((A.along < lo[j] - 0.5) | (A.along > hi[j] + 0.5))
    ok = ~overhang
    return (float(d[ok].max()) if ok.any() else np.inf), j, ok


def line_gap(A: _Line, B: _Line) -> float:
    """Symmetric gap [m] between two raster lines (max of both directed gaps)."""
    return max(_directed_gap(A, B)[0], _directed_gap(B, A)[0])


def _interpolate(
    A: _Line, B: _Line, n: int, region: NDArray[np.bool_], direction: Direction
) -> list[_Line]:
    _, j, ok = _directed_gap(A, B)
    a = A.points[ok]
    b = B.points[j[ok]]
    along_a, along_b = A.along[ok], B.along[j[ok]]
    run_a = A.run[ok]
    H, W = region.shape
    out = []
    for i in range(1, n + 1):
        t = i / (n + 1)
        key = A.key + t * (B.key - A.key)
        along = along_a + t * (along_b - along_a)
        ka = np.clip(np.rint(key), 0, (H if direction == "rows" else W) - 1).astype(int)
        aa = np.clip(np.rint(along), 0, (W if direction == "rows" else H) - 1).astype(int)
        inside = region[ka, aa] if direction == "rows" else region[aa, ka]
        if not inside.any():
            continue
        run = run_a.copy()
        # A point leaving the region ends its run, like a hole on a real line.
        run = np.cumsum(np.r_[True, (run[1:] != run[:-1]) | (inside[1:] != inside[:-1])])
        pts = a + t * (b - a)
        out.append(_Line(key, pts[inside], along[inside], run[inside], interpolated=True))
    return out


def select_lines(
    lines: list[_Line], spacing_m: float, region: NDArray[np.bool_], direction: Direction
) -> list[_Line]:
    """Reduce and pad raster lines so adjacent lines are at most ``spacing_m`` apart.

    The first and last lines are always kept; between them the next kept line is the
    farthest one still within ``spacing_m`` of the current one. Where the very next
    line is already farther, ``ceil(gap / spacing) - 1`` interpolated lines are
    inserted.
    """
    if not lines:
        return []
    kept = [lines[0]]
    i = 0
    n = len(lines)
    while i < n - 1:
        cur = lines[i]

        def ok(j: int, cur: _Line = cur) -> bool:
            return line_gap(cur, lines[j]) <= spacing_m

        # Gallop then bisect for the farthest line within spacing. The gap grows
        # with the line distance; every accepted line is verified, so a
        # non-monotonic gap can only make the choice conservative, never too far.
        if not ok(i + 1):
            nxt = lines[i + 1]
            g = line_gap(cur, nxt)
            if np.isfinite(g):
                kept.extend(
                    _interpolate(cur, nxt, int(np.ceil(g / spacing_m)) - 1, region, direction)
                )
            kept.append(nxt)
            i += 1
            continue
        good, step = i + 1, 1
        bad = n
        while good + step < n:
            if ok(good + step):
                good += step
                step *= 2
            else:
                bad = good + step
                break
        while bad - good > 1:
            mid = (good + bad) // 2
            if ok(mid):
                good = mid
            else:
                bad = mid
        kept.append(lines[good])
        i = good
    return kept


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
    lines = _lines_from_region(cloud, region, direction, jump_m or spacing_m)
    kept = select_lines(lines, spacing_m, region, direction)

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
    """(M, 3) travel direction: to the next waypoint of the segment (last: from previous)."""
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
    return d
