"""Raster lines and the exact, fast test of the gap between two of them.

Owns :class:`_Line` (one pixel row or column of the region: its points in the base frame
[m], ordered along it, in runs), :func:`line_gap` (the largest distance from one line's
points to the other line over the part where they overlap) and :class:`_LineSet`, which
decides ``line_gap(A, B) <= spacing`` for many line pairs at once from bounds given by the
camera's ray geometry, without a nearest-neighbour search for most points.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from backend.core.arrays import F64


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
        return np.asarray(np.maximum(np.take(self._ff, self._row[j] + col), self._start[j]))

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
        return np.asarray(res == 1)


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
