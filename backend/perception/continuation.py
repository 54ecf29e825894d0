"""Whether two clusters of a cloud are one surface cut in two by something in front.

A rail, a post or a scaffold pole between the camera and the part casts a shadow across
the part: DBSCAN then finds the part as two clusters, and the locator would give the
operator only the one nearer the camera. :func:`continues` tells the other half from an
object beside the part: near the part's edge facing it, the part's surface is fitted by a
quadratic height field in its own tangent frame, and the other cluster's points near that
edge must lie on the fit's extension (median residual ≤ ``JOIN_MEDIAN_M``), and something
nearer the camera must lie between them (:func:`shadowed`: the gap between the facing edges
is seen in front, not through). A box or a panel in front stands off the surface by
centimetres (and DBSCAN merges what touches the part), so it is not joined; two coupons in
one plane with nothing in front of the gap between them stay two.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from backend.core.arrays import F64

JOIN_REACH_M = 0.15
"""How far from each other the two clusters' facing edges are looked at [m]."""

JOIN_MEDIAN_M = 0.004
"""Median distance of the other cluster's facing points to the fit's extension [m]."""

PART_FIT_MEDIAN_M = 0.003
"""The fit must hold on the part's own facing points first (median residual) [m]."""

MIN_FACING = 50
"""Points each side needs near the other for a judgement."""

_SAMPLE = 20_000


def _sample(points: F64) -> F64:
    step = max(1, points.shape[0] // _SAMPLE)
    return points[::step]


def _quadratic(x: F64, y: F64) -> F64:
    return np.column_stack([np.ones_like(x), x, y, x * x, x * y, y * y])


OCCLUDER_M = 0.02
"""A gap point is shadowed when the camera sees a point this much nearer at its pixel [m]."""

MIN_SHADOWED = 0.3
"""Share of the gap's sample points that must be shadowed for a join."""


def shadowed(part: F64, other: F64, depth_at: Callable[[F64], tuple[F64, F64]]) -> bool:
    """Whether the gap between ``part`` and ``other`` (their facing points' midpoints) is
    hidden behind something nearer the camera.

    Args:
        part: (N, 3) points of the part [m].
        other: (M, 3) points of the other cluster [m].
        depth_at: Maps points (K, 3) to (their depth along the optical axis, the measured
            depth at their pixels — NaN where there is none) [m].
    """
    from scipy.spatial import cKDTree

    P, Q = _sample(np.asarray(part, float)), _sample(np.asarray(other, float))
    d, j = cKDTree(P).query(Q, distance_upper_bound=JOIN_REACH_M)
    near = np.isfinite(d)
    if near.sum() < MIN_FACING:
        return False
    mid = 0.5 * (Q[near] + P[j[near]])
    mid = mid[:: max(1, mid.shape[0] // 400)]
    own, seen = depth_at(mid)
    return float(np.mean(seen < own - OCCLUDER_M)) >= MIN_SHADOWED


def continues(part: F64, other: F64) -> bool:
    """Whether ``other`` (M, 3) lies on the continuation of ``part`` (N, 3) [m] across
    the gap between them (see the module docstring)."""
    from scipy.spatial import cKDTree

    P, Q = _sample(np.asarray(part, float)), _sample(np.asarray(other, float))
    if P.shape[0] < MIN_FACING or Q.shape[0] < MIN_FACING:
        return False
    d_q, _ = cKDTree(P).query(Q, distance_upper_bound=JOIN_REACH_M)
    q_near = Q[np.isfinite(d_q)]
    if q_near.shape[0] < MIN_FACING:
        return False
    d_p, _ = cKDTree(q_near).query(P, distance_upper_bound=JOIN_REACH_M)
    p_near = P[np.isfinite(d_p)]
    if p_near.shape[0] < MIN_FACING:
        return False
    centre = p_near.mean(axis=0)
    _, vecs = np.linalg.eigh(np.cov((p_near - centre).T))
    frame: NDArray[np.float64] = vecs[:, ::-1]  # tangent, tangent, normal
    lp, lq = (p_near - centre) @ frame, (q_near - centre) @ frame
    coef, *_ = np.linalg.lstsq(_quadratic(lp[:, 0], lp[:, 1]), lp[:, 2], rcond=None)
    own = np.abs(_quadratic(lp[:, 0], lp[:, 1]) @ coef - lp[:, 2])
    if float(np.median(own)) > PART_FIT_MEDIAN_M:
        return False
    across = np.abs(_quadratic(lq[:, 0], lq[:, 1]) @ coef - lq[:, 2])
    return float(np.median(across)) <= JOIN_MEDIAN_M
