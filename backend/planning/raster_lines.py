"""The region's raster lines and their reduction to the line spacing.

Owns :func:`_lines_from_region` (each pixel row or column of the region is a line: its
points in the base frame [m], in runs split where it leaves the region or jumps in
depth), the camera geometry the gap test bounds distances with (:func:`_line_fans`,
:func:`_ray_slack`) and :func:`select_lines`: lines are *reduced* (a line is kept only
when the next one kept would be farther than ``spacing_m``) and *padded* (interpolated
lines where even the next line with data is farther).
"""

from __future__ import annotations

import itertools
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from backend.core.arrays import F64
from backend.perception import PerceptionError, PixelCloud

from .errors import PlanInputError
from .line_set import _directed_gap, _Line, _LineSet, line_gap

Direction = Literal["rows", "cols"]
"""Raster lines along pixel rows or columns."""


def _lines_from_region(
    cloud: PixelCloud, region: NDArray[np.bool_], direction: Direction, jump_m: float
) -> _LineSet:
    """The region's raster lines: the points of each pixel row (column) in the region,
    ordered along it, in runs split where the line leaves the region or a step is
    longer than ``jump_m`` [m]."""
    reg = np.asarray(region, dtype=bool)
    if reg.shape != cloud.index.shape:
        raise PerceptionError(f"image mask must have shape {cloud.index.shape}, got {reg.shape}")
    # Walk the pixel grid line-major (a row of `grid` is one raster line): the points
    # come out ordered by (line, along) without a sort, each pixel holding one point.
    grid = np.where(reg, cloud.index, -1)
    if direction == "cols":
        grid, reg = grid.T, reg.T
    flat = grid.ravel()
    sel = np.flatnonzero(flat >= 0)
    if sel.size == 0:
        raise PlanInputError("the region has no valid depth pixel", field="roi")
    # Line of each point from the count per grid line (much cheaper than a division).
    key = np.repeat(np.arange(grid.shape[0]), np.count_nonzero(grid >= 0, axis=1))
    along = sel - key * grid.shape[1]
    # Pixels outside the region passed so far on the line: a change between two
    # neighbours means the line left the region (a hole) between them.
    hole_count = np.cumsum(~reg, axis=1, dtype=np.int32).ravel()[sel]
    xyz = np.take(cloud.xyz, flat[sel], axis=1)
    pts = xyz.T  # (N, 3) view; each line's points are a slice of it
    same_line = key[1:] == key[:-1]
    step = np.diff(xyz, axis=1)
    jump = np.sqrt(np.einsum("kn,kn->n", step, step)) > jump_m
    leaves_region = hole_count[1:] != hole_count[:-1]
    change = ~same_line | jump | leaves_region
    new_run = np.concatenate([[True], change])
    run_end = np.concatenate([change, [True]])
    run = np.cumsum(new_run) - 1
    bounds = np.concatenate([[0], np.flatnonzero(~same_line) + 1, [sel.size]])
    along_f = along.astype(np.float64)
    lines = [
        _Line(float(key[a]), pts[a:b], along_f[a:b], run[a:b])
        for a, b in itertools.pairwise(bounds)
    ]
    return _LineSet(
        lines,
        xyz,
        _ray_slack(cloud, direction, flat[sel], key, along, xyz, bounds),
        along,
        bounds,
        sel,
        grid.shape,
        run,
        new_run,
        run_end,
        _line_fans(cloud, direction, key[bounds[:-1]]),
        cloud.camera_center,
    )


def _line_fans(cloud: PixelCloud, direction: Direction, keys: NDArray[np.intp]) -> F64:
    """(L, 12) the fan of camera rays of each pixel row (or column) ``keys`` (L,).

    The ray of the pixel at along coordinate t is, in the base frame,
    ``(p0 + t·vlen)·e1 + q·e2`` with e1, e2 orthonormal and n = e1 × e2 the normal
    of the fan's plane. Columns: e1 (0:3), e2 (3:6), n (6:9), p0, q, vlen.
    """
    Kinv = np.linalg.inv(cloud.K)
    R = cloud.T_base_camera[:3, :3]
    k = keys.astype(np.float64)
    if direction == "rows":  # pixel (t, key)
        P0 = np.outer(k, Kinv[:, 1]) + Kinv[:, 2]
        V = Kinv[:, 0]
    else:  # pixel (key, t)
        P0 = np.outer(k, Kinv[:, 0]) + Kinv[:, 2]
        V = Kinv[:, 1]
    vlen = float(np.linalg.norm(V))
    e1 = V / vlen
    p0 = P0 @ e1
    perp = P0 - p0[:, None] * e1
    q = np.linalg.norm(perp, axis=1)
    e2 = perp / q[:, None]
    n = np.cross(e1, e2)
    out = np.empty((keys.size, 12))
    out[:, 0:3] = e1 @ R.T
    out[:, 3:6] = e2 @ R.T
    out[:, 6:9] = n @ R.T
    out[:, 9], out[:, 10], out[:, 11] = p0, q, vlen
    return out


def _ray_slack(
    cloud: PixelCloud,
    direction: Direction,
    idx: NDArray[np.intp],
    key: NDArray[np.intp],
    along: NDArray[np.intp],
    xyz: F64,
    bounds: NDArray[np.intp],
) -> F64:
    """(L,) bound [m] on the distance of each line's points from the camera rays of
    their pixels: the cloud's own bound if it has one (a back-projected cloud), else
    from each point to the point of its ray at its depth, plus a margin for rounding."""
    if np.isfinite(cloud.ray_error_m):
        return np.full(bounds.size - 1, cloud.ray_error_m + 1e-9)
    u, v = (along, key) if direction == "rows" else (key, along)
    z = cloud.depth[idx]
    K, T = cloud.K, cloud.T_base_camera
    H, W = cloud.shape
    y_row = (np.arange(H) - K[1, 2]) / K[1, 1]
    x_col = (np.arange(W) - K[0, 2]) / K[0, 0]
    x_row = -K[0, 1] * y_row / K[0, 0]
    dev2 = np.zeros(z.size)
    for k in range(3):
        col = T[k, 0] * x_col
        row = T[k, 0] * x_row + T[k, 1] * y_row + T[k, 2]
        dev2 += np.square(xyz[k] - ((col[u] + row[v]) * z + T[k, 3]))
    slack = np.sqrt(np.maximum.reduceat(dev2, bounds[:-1])) + 1e-9
    behind = np.logical_or.reduceat(~(z > 0), bounds[:-1])  # then no ray bound
    return np.where(behind, np.inf, slack)


def _interpolate(
    A: _Line, B: _Line, n: int, region: NDArray[np.bool_], direction: Direction
) -> list[_Line]:
    """``n`` lines interpolated between lines A and B where they overlap, split into
    runs where they leave the region (H, W)."""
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


def _bisection_mids(good: int, bad: int, levels: int) -> list[int]:
    """The lines a bisection of (good, bad) may test in its next ``levels`` steps."""
    out: list[int] = []
    spans = [(good, bad)]
    for _ in range(levels):
        nxt = []
        for g, b in spans:
            if b - g > 1:
                m = (g + b) // 2
                out.append(m)
                nxt += [(g, m), (m, b)]
        spans = nxt
    return out


def select_lines(
    lineset: _LineSet, spacing_m: float, region: NDArray[np.bool_], direction: Direction
) -> list[_Line]:
    """Reduce and pad raster lines so adjacent lines are at most ``spacing_m`` apart.

    The first and last lines are always kept; between them the next kept line is the
    farthest one still within ``spacing_m`` of the current one. Where the very next
    line is already farther, ``ceil(gap / spacing) - 1`` interpolated lines are
    inserted. "Within" is ``line_gap(a, b) <= spacing_m``, decided by
    :meth:`_LineSet.within_many` for the lines the search may test next, together.
    """
    lines = lineset.lines
    if not lines:
        return []
    kept = [lines[0]]
    i = 0
    n = len(lines)
    last_step = 16
    while i < n - 1:
        cur = lines[i]
        memo: dict[int, bool] = {}

        def prefetch(js: list[int], i: int = i, memo: dict[int, bool] = memo) -> None:
            todo = sorted({j for j in js if j not in memo and j < n})
            if todo:
                res = lineset.within_many(i, np.array(todo, dtype=np.intp), spacing_m)
                memo.update(zip(todo, res.tolist(), strict=True))

        def ok(j: int, memo: dict[int, bool] = memo) -> bool:
            if j not in memo:
                prefetch([j])
            return memo[j]

        # Gallop then bisect for the farthest line within spacing. The gap grows
        # with the line distance; every accepted line is verified, so a
        # non-monotonic gap can only make the choice conservative, never too far.
        # The lines this search tests are decided together, guessing from the
        # previous step that it will stop between the same powers of two.
        m = max(last_step, 1).bit_length()
        guess = [i + (1 << k) for k in range(m + 1)]
        lo_, hi_ = i + (1 << (m - 1)), i + (1 << m)
        guess += list(range(lo_ + 1, hi_)) if hi_ - lo_ <= 32 else _bisection_mids(lo_, hi_, 4)
        prefetch(guess)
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
            if good + step not in memo:
                prefetch([i + (step << k) for k in range(1, 5)])  # the next gallop steps
            if ok(good + step):
                good += step
                step *= 2
            else:
                bad = good + step
                break
        while bad - good > 1:
            mid = (good + bad) // 2
            if mid not in memo:
                prefetch(
                    list(range(good + 1, bad))
                    if bad - good <= 24
                    else _bisection_mids(good, bad, 3)
                )
            if ok(mid):
                good = mid
            else:
                bad = mid
        kept.append(lines[good])
        last_step = good - i
        i = good
    return kept
