"""Triangle-soup geometry of the exact checks: closest points, bisection, sampling, clipping.

Triangles are (T, 3, 3) arrays of corners [m]. :func:`surface_samples` covers triangles
with points no farther than a chosen distance from any surface point (the pre-filter's
lower bounds, :mod:`sim.truth_scene`); :func:`clip_outside_ball` keeps what lies outside
a contact patch's ball (see the contact patch rule of :mod:`sim.truth`). Both cut
triangles by longest-edge bisection.
"""

from __future__ import annotations

import numpy as np

from backend.core.arrays import F64

PATCH_EDGE_M = 0.001
"""Edge length [m] down to which part triangles crossing a contact patch's sphere are cut."""


def closest_point_on_triangles(p: F64, a: F64, b: F64, c: F64) -> F64:
    """Closest points (N, 3) of triangles a b c (each (N, 3)) to points p (N, 3).

    Ericson, Real-Time Collision Detection 5.1.5 (Voronoi regions of the vertices and
    edges, else the face), vectorised.
    """
    ab, ac, ap = b - a, c - a, p - a
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3 = np.einsum("ij,ij->i", ab, bp)
    d4 = np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5 = np.einsum("ij,ij->i", ab, cp)
    d6 = np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    den = np.where(np.abs(va + vb + vc) > 1e-300, va + vb + vc, 1e-300)
    v = vb / den
    w = vc / den
    out = a + v[:, None] * ab + w[:, None] * ac  # inside the face
    with np.errstate(divide="ignore", invalid="ignore"):
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        t_ac = d2 / (d2 - d6)
        t_ab = d1 / (d1 - d3)
    regions = [
        ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), b + np.nan_to_num(t_bc)[:, None] * (c - b)),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + np.nan_to_num(t_ac)[:, None] * ac),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + np.nan_to_num(t_ab)[:, None] * ab),
        ((d6 >= 0) & (d5 <= d6), c),
        ((d3 >= 0) & (d4 <= d3), b),
        ((d1 <= 0) & (d2 <= 0), a),
    ]
    for sel, q in regions:  # later ones take precedence, as in Ericson's early returns
        out = np.where(sel[:, None], q, out)
    return np.asarray(out)


def _bisect(tris: F64) -> F64:
    """(2T, 3, 3) triangles (T, 3, 3) split at the midpoint of their longest edge.

    Repeated, this keeps the pieces' shape bounded (a long sliver is cut across, not
    into ever thinner slivers).
    """
    e = tris - np.roll(tris, 1, axis=1)  # edge k runs from corner k-1 to corner k
    i = np.argmax(np.einsum("tki,tki->tk", e, e), axis=1)
    n = np.arange(tris.shape[0])
    a, b, c = tris[n, (i - 1) % 3], tris[n, i], tris[n, (i + 1) % 3]
    mid = 0.5 * (a + b)
    return np.concatenate([np.stack([a, mid, c], 1), np.stack([mid, b, c], 1)])


def _longest_edge(tris: F64) -> F64:
    e = tris - np.roll(tris, 1, axis=1)
    return np.asarray(np.sqrt(np.einsum("tki,tki->tk", e, e)).max(axis=1))


def surface_samples(tris: F64, edge_m: float, centre: F64, radius: float) -> F64:
    """Vertices (M, 3) of triangles (T, 3, 3) subdivided to edges ≤ ``edge_m`` [m].

    Every point of the triangles within ``radius`` of ``centre`` is within
    ``edge_m / √3`` of a returned vertex (a triangle with edges ≤ e has every point
    within e/√3 of a corner); triangles entirely farther are dropped on the way.
    """
    out: list[F64] = []
    t = np.asarray(tris, dtype=np.float64).reshape(-1, 3, 3)
    while t.shape[0]:
        m = t.mean(axis=1)
        reach = np.sqrt(np.einsum("tki,tki->tk", t - m[:, None], t - m[:, None])).max(axis=1)
        t = t[np.linalg.norm(m - centre, axis=1) - reach <= radius]
        small = _longest_edge(t) <= edge_m
        out.append(t[small].reshape(-1, 3))
        t = _bisect(t[~small])
    P = np.concatenate(out) if out else np.zeros((0, 3))
    return np.asarray(np.unique(np.round(P, 9), axis=0))


def clip_outside_ball(tris: F64, w: F64, rho: float, edge_m: float = PATCH_EDGE_M) -> F64:
    """Triangles (K, 3, 3) covering the surface of ``tris`` (T, 3, 3) outside B(w, ρ).

    Triangles inside the ball are dropped, those outside kept; those crossing its sphere
    are cut in halves until their edges are ≤ ``edge_m`` and the pieces still crossing are
    kept whole (a fringe of at most ``edge_m`` inside the ball).
    """
    keep: list[F64] = []
    t = np.asarray(tris, dtype=np.float64).reshape(-1, 3, 3)
    while t.shape[0]:
        n = t.shape[0]
        inside = np.all(np.linalg.norm(t - w, axis=2) <= rho, axis=1)
        near = (
            np.linalg.norm(
                closest_point_on_triangles(np.broadcast_to(w, (n, 3)), t[:, 0], t[:, 1], t[:, 2])
                - w,
                axis=1,
            )
            < rho
        )
        cross = near & ~inside
        done = ~near | (cross & (_longest_edge(t) <= edge_m))
        keep.append(t[done])
        t = _bisect(t[cross & ~done])
    return np.concatenate(keep) if keep else np.zeros((0, 3, 3))


__all__ = ["PATCH_EDGE_M", "clip_outside_ball", "closest_point_on_triangles", "surface_samples"]
