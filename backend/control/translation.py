"""Tangent-plane motion toward a waypoint (thesis Eqs. 4.3–4.4, Alg. 4).

The vector to the next waypoint is projected into the tool's x-y plane (the tangent
plane once the lasers hold the tool normal), so depth errors of the planned waypoint
along the normal do not fight the force control; it is scaled to the target speed and
slowed when the remaining in-plane distance would be covered within one loop.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from backend.core.arrays import F64


class TangentStep(NamedTuple):
    """Result of :func:`tangent_velocity`.

    Attributes:
        velocity: Base-frame velocity (3,) in the tangent plane [m/s].
        distance_m: In-plane distance |dP_proj| to the waypoint [m] (Alg. 4's t).
    """

    velocity: F64
    distance_m: float


def _tangent_floats(delta: ArrayLike, R_base_tcp: ArrayLike) -> tuple[float, float, float]:
    (x0, y0, _), (x1, y1, _), (x2, y2, _) = np.asarray(R_base_tcp, dtype=np.float64).tolist()
    d0, d1, d2 = np.asarray(delta, dtype=np.float64).tolist()
    a = d0 * x0 + d1 * x1 + d2 * x2
    b = d0 * y0 + d1 * y1 + d2 * y2
    return a * x0 + b * y0, a * x1 + b * y1, a * x2 + b * y2


def project_tangent(delta: ArrayLike, R_base_tcp: ArrayLike) -> F64:
    """``dP_proj = (Δ·dx) dx + (Δ·dy) dy`` (Eq. 4.3) with dx, dy the tool x, y axes."""
    return np.array(_tangent_floats(delta, R_base_tcp))


def tangent_velocity(
    p_tcp: ArrayLike,
    p_waypoint: ArrayLike,
    R_base_tcp: ArrayLike,
    *,
    speed_m_s: float,
    loop_mean_s: float,
) -> TangentStep:
    """In-plane velocity toward a waypoint, ``s_c = min(t / t̄, s)`` (Alg. 4).

    Args:
        p_tcp: Current tcp position (3,) in the base frame [m].
        p_waypoint: Target waypoint (3,) [m].
        R_base_tcp: Current tool orientation (3, 3).
        speed_m_s: Target tcp speed s [m/s].
        loop_mean_s: Mean loop time t̄ [s].
    """
    delta = np.asarray(p_waypoint, dtype=np.float64) - np.asarray(p_tcp, dtype=np.float64)
    e0, e1, e2 = _tangent_floats(delta, R_base_tcp)
    t = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    if t < 1e-12:
        return TangentStep(np.zeros(3), t)
    k = min(t / max(loop_mean_s, 1e-6), speed_m_s) / t
    return TangentStep(np.array([e0 * k, e1 * k, e2 * k]), t)


def along_track_distance(p_tcp: ArrayLike, p_waypoint: ArrayLike, velocity: ArrayLike) -> float:
    """``q = (P_{t+1} − P_r) · v / |v|`` [m] (Eq. 4.4): signed distance left along the motion.

    Returns inf for a zero velocity (no direction yet).
    """
    v0, v1, v2 = np.asarray(velocity, dtype=np.float64).tolist()
    n = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    if n < 1e-12:
        return float("inf")
    d = np.asarray(p_waypoint, dtype=np.float64) - np.asarray(p_tcp, dtype=np.float64)
    d0, d1, d2 = d.tolist()
    return float((d0 * v0 + d1 * v1 + d2 * v2) / n)


def waypoint_reached(distance_m: float, along_m: float, stop_radius_m: float) -> bool:
    """Reached when the in-plane distance is within the stop radius, or it was passed.

    Args:
        distance_m: In-plane distance |dP_proj| [m].
        along_m: Along-track distance q of Eq. 4.4 [m] (≤ 0 once passed).
        stop_radius_m: Stop radius r [m].
    """
    return distance_m < stop_radius_m or along_m < 0.0
