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
from backend.perception.errors import PerceptionError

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
    _bounds: tuple[NDArray[np.bool_], F64, F64] | None = field(default=None, repr=False)

    @property
    def tree(self) -> cKDTree:
        if self._tree is None:
            self._tree = cKDTree(self.points)
        return self._tree

    def run_bounds(self) -> tuple[NDArray[np.bool_], F64, F64]:
        """Per point: is it a run end; and the along-range of its run."""
        if self._bounds is None:
            change = self.run[1:] != self.run[:-1]
            starts = np.concatenate([[True], change])
            ends = np.concatenate([change, [True]])
            rid = np.cumsum(starts) - 1
            lo = self.along[starts][rid]
            hi = self.along[ends][rid]
            self._bounds = (starts | ends, lo, hi)
        return self._bounds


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


def _ragged(a: NDArray[np.intp], b: NDArray[np.intp]) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """The ranges a[t]..b[t]-1 (each non-empty) concatenated, and where each begins."""
    n = b - a
    seg = np.zeros(n.size, dtype=np.intp)
    np.cumsum(n[:-1], out=seg[1:])
    return np.arange(int(n.sum())) + np.repeat(a - seg, n), seg


class _LineSet:
    """The region's raster lines and a fast, exact ``line_gap(A, B) <= spacing``.

    :meth:`within_many` decides that for many line pairs at once, for most points of
    a line without a nearest-neighbour search, from bounds on the distance d(a, B)
    of a point a of line A to line B:

    * upper: the distance to B's point at the same along coordinate (or the nearest
      one before it);
    * lower: the distance from a to the plane of the fan of camera rays through B's
      pixels, less a bound on the distance of B's points from their pixels' rays
      (:func:`_ray_slack`);
    * a does not overhang B when every run end of B is farther than the upper bound
      (a's nearest neighbour is then no run end).

    The gap is at most ``spacing`` iff no point that does not overhang is farther and
    one such point exists. A few evenly spaced points of each line settle most
    pairs. The points the bounds leave open get their exact nearest neighbour and
    the rule of :func:`_directed_gap`: the search covers only B's points whose rays
    pass closer to a than the upper bound (a window along B, from the fan geometry).
    """

    _SAMPLE = 8  # evenly spaced points per line tried first
    _BLOCK = 1 << 20  # point pairs per block of the exact search
    _FEW = 512  # open points searched without trying the samples first

    def __init__(
        self,
        lines: list[_Line],
        xyz: F64,
        slack: F64,
        along: NDArray[np.intp],
        bounds: NDArray[np.intp],
        pixel: NDArray[np.intp],
        grid: tuple[int, int],
        run: NDArray[np.intp],
        run_start: NDArray[np.bool_],
        run_end: NDArray[np.bool_],
        fans: F64,
        center: F64,
    ) -> None:
        self.lines = lines
        # Coordinates as separate rows: 1-D gathers and arithmetic are much cheaper
        # than on (n, 3) blocks.
        self._X, self._Y, self._Z = xyz
        self._col = along  # (N,) along coordinate of each point [px]
        self._along = along.astype(np.float64)
        self._length = grid[1]  # pixels along a line
        self._start = bounds  # (L + 1,) first point of each line
        # Flat line-major pixel grid of the point at that pixel or, where there is
        # none, the nearest one before it in raster order; clamped to a line's first
        # point (`_at`), every look-up gives a point of that line.
        kind = np.int32 if pixel.size < 2**31 else np.int64
        ff = np.full(grid[0] * grid[1], -1, dtype=kind)
        ff[pixel] = np.arange(pixel.size, dtype=kind)
        self._ff = np.maximum.accumulate(ff)
        self._row = np.array([int(L.key) * grid[1] for L in lines], dtype=np.intp)
        # Run ends and each point's run range along the line (as _Line.run_bounds).
        self._is_end = run_start | run_end
        self._lo = self._along[run_start][run]
        self._hi = self._along[run_end][run]
        self._ends = np.flatnonzero(self._is_end)  # (E,) sorted
        self._end_start = np.searchsorted(self._ends, bounds)  # (L + 1,)
        self._fan = fans  # (L, 12), see _line_fans
        self._c = center
        self._offset = fans[:, 6:9] @ center  # (L,) fan plane: n·x = offset
        self._slack = slack  # (L,) see _ray_slack
        n = np.diff(bounds)
        m = np.minimum(n, self._SAMPLE)
        self._sample_start = np.concatenate([[0], np.cumsum(m)])
        t = np.arange(int(m.sum())) - np.repeat(self._sample_start[:-1], m)
        span = np.repeat(n - 1, m) / np.maximum(np.repeat(m - 1, m), 1)
        self._samples = np.repeat(bounds[:-1], m) + np.rint(t * span).astype(np.intp)

    def within_many(self, i: int, js: NDArray[np.intp], spacing_m: float) -> NDArray[np.bool_]:
        """(J,) ``line_gap(lines[i], lines[j]) <= spacing_m`` for each j of ``js``."""
        js = np.asarray(js, dtype=np.intp)
        ok = self._forward(i, js, spacing_m)
        if ok.any():
            ok[ok] = self._backward(i, js[ok], spacing_m)
        return ok

    # ------------------------------------------------------------------ bounds

    def _at(self, j: NDArray[np.intp] | int, col: NDArray[np.intp]) -> NDArray[np.intp]:
        """Line j's point at along ``col`` or the nearest one before it (its first
        point if none); j and col broadcast."""
        return np.maximum(np.take(self._ff, self._row[j] + col), self._start[j])

    def _dist2(self, g: NDArray[np.intp], x: F64, y: F64, z: F64) -> F64:
        """Squared distances from (x, y, z) to the points ``g`` (broadcast)."""
        out = np.square(np.take(self._X, g) - x)
        out += np.square(np.take(self._Y, g) - y)
        out += np.square(np.take(self._Z, g) - z)
        return out

    def _end_dist2(self, lo: int, hi: int, x: F64, y: F64, z: F64) -> F64:
        """(n, hi - lo) squared distance from points (n,) to the nearest run end of
        each line lo..hi-1."""
        e0, e1 = self._end_start[lo], self._end_start[hi]
        d2 = self._dist2(self._ends[e0:e1][None, :], x[:, None], y[:, None], z[:, None])
        return np.asarray(np.minimum.reduceat(d2, self._end_start[lo:hi] - e0, axis=1))

    def _window(self, j: NDArray[np.intp], g: NDArray[np.intp], up2: F64) -> NDArray[np.intp]:
        """(n, 2) first and last index of the points of lines j (n,) that may be
        nearer to points g (n,) than sqrt(up2): those whose pixel rays pass nearer.

        In the plane of line j's ray fan, with a's in-plane polar angle θ and radius
        ρ and its distance h from the plane, a ray at angle φ passes at
        sqrt(h² + ρ²·sin²(φ - θ)) (|φ - θ| <= 90°): the rays nearer than D lie within
        θ ± asin(sqrt(D² - h²)/ρ), an along interval, padded by a pixel each way.
        """
        F = self._fan[j]
        wx, wy, wz = self._X[g] - self._c[0], self._Y[g] - self._c[1], self._Z[g] - self._c[2]
        a1 = wx * F[:, 0] + wy * F[:, 1] + wz * F[:, 2]  # along e1 (sin θ·ρ)
        a2 = wx * F[:, 3] + wy * F[:, 4] + wz * F[:, 5]  # along e2 (cos θ·ρ)
        h = wx * F[:, 6] + wy * F[:, 7] + wz * F[:, 8]
        rho2 = a1 * a1 + a2 * a2
        lim = np.sqrt(up2) * (1 + 1e-9) + self._slack[j] + 1e-12
        lim2 = lim * lim
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            sh = np.sqrt(np.clip((lim2 - h * h) / rho2, 0.0, 1.0))  # sin of the half-width
            ch = np.sqrt(1.0 - sh * sh)
            p0, q, vlen = F[:, 9], F[:, 10], F[:, 11]
            den = a2 * ch - a1 * sh  # cos(θ + half)·ρ: <= 0 past the fan's edge
            t_hi = np.where(den > 0, (q * (a1 * ch + a2 * sh) / den - p0) / vlen, np.inf)
            den = a2 * ch + a1 * sh  # cos(θ - half)·ρ
            t_lo = np.where(den > 0, (q * (a1 * ch - a2 * sh) / den - p0) / vlen, -np.inf)
        # Whole line: no finite bound, a point behind the fan's half-plane or next to
        # the camera (every ray passes nearer than D).
        whole = ~np.isfinite(lim) | ~(a2 > 0) | (rho2 + h * h < lim2)
        t_lo[whole], t_hi[whole] = -np.inf, np.inf
        top = self._length - 1
        lo = self._at(j, np.clip(np.ceil(t_lo - 1) - 1, 0, top).astype(np.intp))
        lo += self._along[lo] < t_lo - 1
        hi = self._at(j, np.clip(np.floor(t_hi + 1), 0, top).astype(np.intp))
        empty = (lo > hi) | (self._along[hi] > t_hi + 1)
        lo[empty], hi[empty] = self._start[j][empty], self._start[j + 1][empty] - 1
        return np.stack([lo, hi], axis=1)

    def _nearest(
        self, j: NDArray[np.intp], g: NDArray[np.intp], up2: F64
    ) -> tuple[F64, NDArray[np.bool_]]:
        """Exact nearest distance [m] of points g (n,) to lines j (n,), given upper
        bounds up2 of its square, and whether each point overhangs its line (the rule
        of :func:`_directed_gap`)."""
        win = self._window(j, g, up2)
        n = win[:, 1] - win[:, 0] + 1
        d = np.empty(g.size)
        over = np.empty(g.size, dtype=bool)
        cum = np.cumsum(n)
        cut = np.searchsorted(cum, np.arange(1, 1 + int(cum[-1]) // self._BLOCK) * self._BLOCK)
        for a, b in itertools.pairwise([0, *np.unique(cut).tolist(), g.size]):
            if a == b:
                continue
            nb, gb = n[a:b], g[a:b]
            idx, seg = _ragged(win[a:b, 0], win[a:b, 1] + 1)
            rep = np.repeat(gb, nb)
            d2 = self._dist2(idx, self._X[rep], self._Y[rep], self._Z[rep])
            m = np.minimum.reduceat(d2, seg)
            hit = np.flatnonzero(d2 == np.repeat(m, nb))
            nn = idx[hit[np.searchsorted(hit, seg)]]  # first nearest of each point
            al = self._along[gb]
            d[a:b] = np.sqrt(m)
            over[a:b] = self._is_end[nn] & ((al < self._lo[nn] - 0.5) | (al > self._hi[nn] + 0.5))
        return d, over

    # -------------------------------------------------------------- decisions

    def _stages(self, n_open: int) -> tuple[str, ...]:
        """Exact searches for ``n_open`` points left open: all at once when they are
        few, else the samples first (a line too far usually shows it there)."""
        return ("all",) if n_open <= self._FEW else ("samples", "all")

    def _decide(
        self,
        pair: NDArray[np.intp],
        j: NDArray[np.intp],
        g: NDArray[np.intp],
        up2: F64,
        sure: NDArray[np.bool_],
        s: float,
    ) -> NDArray[np.int8]:
        """Decide K pairs from the exact nearest neighbours of some of their points.

        Args:
            pair: (P,) pair (0..K-1) of each point.
            j: (P,) the line the point is measured against.
            g: (P,) the point (global index).
            up2: (P,) upper bound of its squared nearest distance.
            sure: (K,) whether the pair is known to have a point within s that does
                not overhang.
            s: spacing [m].

        Returns:
            (K,) 0 where a point that does not overhang is farther than s; else 1
            where one within s that does not overhang is known; else -1.
        """
        K = sure.size
        d, over = self._nearest(j, g, up2)
        too_far = np.bincount(pair[(d > s) & ~over], minlength=K) > 0
        overlap = sure | (np.bincount(pair[~over], minlength=K) > 0)
        return np.where(too_far, 0, np.where(overlap, 1, -1)).astype(np.int8)

    def _forward(self, i: int, js: NDArray[np.intp], s: float) -> NDArray[np.bool_]:
        """(J,) line i's directed gap to each line of ``js`` is <= s."""
        s2 = s * s
        a, b = self._start[i], self._start[i + 1]
        x, y, z, col = self._X[a:b], self._Y[a:b], self._Z[a:b], self._col[a:b]
        # The samples first: a line with a sample surely too far is out.
        rel = self._samples[self._sample_start[i] : self._sample_start[i + 1]] - a
        xs, ys, zs = x[rel, None], y[rel, None], z[rel, None]
        lo, hi = int(js.min()), int(js.max()) + 1
        N = self._fan[js, 6:9]
        low = np.abs(xs * N[:, 0] + ys * N[:, 1] + zs * N[:, 2] - self._offset[js])  # (S, J)
        far = ((low - self._slack[js]) > s).T  # (J, S)
        dE2 = self._end_dist2(lo, hi, xs[:, 0], ys[:, 0], zs[:, 0])[:, js - lo].T
        up2s = self._dist2(self._at(js[:, None], col[rel]), xs[:, 0], ys[:, 0], zs[:, 0])
        ok = np.zeros(js.size, dtype=bool)
        live = np.flatnonzero(~(far & (dE2 > up2s)).any(axis=1))
        if live.size == 0:
            return ok
        jl, dE2 = js[live], dE2[live]
        up2 = self._dist2(self._at(jl[:, None], col), x, y, z)  # (J', n)
        out = up2 > s2
        sure = np.asarray((~out[:, rel] & (dE2 > up2[:, rel])).any(axis=1))
        res = np.where(~out.any(axis=1) & sure, 1, -1).astype(np.int8)
        for stage in self._stages(int(out[res < 0].sum())):
            open_ = np.flatnonzero(res < 0)
            if open_.size == 0:
                break
            t, u = np.nonzero(out[open_][:, rel] if stage == "samples" else out[open_])
            if stage == "samples":
                u = rel[u]
            else:  # the samples too, to find a point that does not overhang
                t = np.concatenate([t, np.repeat(np.arange(open_.size), rel.size)])
                u = np.concatenate([u, np.tile(rel, open_.size)])
            if t.size == 0:
                continue
            r = self._decide(t, jl[open_][t], a + u, up2[open_][t, u], sure[open_], s)
            res[open_[r == 0]] = 0
            if stage == "all":
                res[open_[r == 1]] = 1
        for t_ in np.flatnonzero(res < 0).tolist():  # every point seems to overhang
            res[t_] = line_gap(self.lines[i], self.lines[int(jl[t_])]) <= s  # both ways
        ok[live] = res == 1
        return ok

    def _backward(self, i: int, js: NDArray[np.intp], s: float) -> NDArray[np.bool_]:
        """(J,) each line of ``js`` has a directed gap <= s to line i."""
        s2 = s * s
        a, b = self._start[js], self._start[js + 1]
        idx, seg = _ragged(a, b)
        x, y, z = np.take(self._X, idx), np.take(self._Y, idx), np.take(self._Z, idx)
        up2 = self._dist2(self._at(i, np.take(self._col, idx)), x, y, z)
        ss = self._sample_start
        sidx, sseg = _ragged(ss[js], ss[js + 1])
        m = ss[js + 1] - ss[js]
        sp = self._samples[sidx] - np.repeat(a - seg, m)  # each sample's place in idx
        s_line = np.repeat(np.arange(js.size), m)
        xs, ys, zs = x[sp], y[sp], z[sp]
        dE2 = self._end_dist2(i, i + 1, xs, ys, zs)[:, 0]
        slack = float(self._slack[i])
        N = self._fan[i, 6:9]
        low = np.abs(xs * N[0] + ys * N[1] + zs * N[2] - self._offset[i]) - slack
        res = np.full(js.size, -1, dtype=np.int8)
        res[np.logical_or.reduceat((low > s) & (dE2 > up2[sp]), sseg)] = 0
        out = up2 > s2
        sure = np.logical_or.reduceat(~out[sp] & (dE2 > up2[sp]), sseg)
        res[(res < 0) & ~np.logical_or.reduceat(out, seg) & sure] = 1
        line = np.repeat(np.arange(js.size), b - a)
        for stage in self._stages(int(out[res[line] < 0].sum())):
            open_ = np.flatnonzero(res < 0)
            if open_.size == 0:
                break
            remap = np.full(js.size, -1, dtype=np.intp)
            remap[open_] = np.arange(open_.size)
            if stage == "samples":
                pt = sp[(res[s_line] < 0) & out[sp]]
            else:  # the samples too, to find a point that does not overhang
                pt = np.concatenate([np.flatnonzero(out & (res[line] < 0)), sp[res[s_line] < 0]])
            if pt.size == 0:
                continue
            r = self._decide(remap[line[pt]], np.full(pt.size, i), idx[pt], up2[pt], sure[open_], s)
            res[open_[r == 0]] = 0
            if stage == "all":
                res[open_[r == 1]] = 1
        for t in np.flatnonzero(res < 0).tolist():  # every point seems to overhang
            res[t] = line_gap(self.lines[i], self.lines[int(js[t])]) <= s
        return res == 1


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
