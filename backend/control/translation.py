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
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]


class TangentStep(NamedTuple):
    """Result of :func:`tangent_velocity`.

    Attributes:
        velocity: Base-frame velocity (3,) in the tangent plane [m/s].
        distance_m: In-plane distance |dP_proj| to the waypoint [m] (Alg. 4's t).
    """

    velocity: F64
    distance_m: float


def project_tangent(delta: ArrayLike, R_base_tcp: ArrayLike) -> F64:
    """``dP_proj = (Δ·dx) dx + (Δ·dy) dy`` (Eq. 4.3) with dx, dy the tool x, y axes."""
    R = np.asarray(R_base_tcp, dtype=np.float64)
    d = np.asarray(delta, dtype=np.float64)
    dx, dy = R[:, 0], R[:, 1]
    return np.asarray(np.dot(d, dx) * dx + np.dot(d, dy) * dy, dtype=np.float64)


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
    dp = project_tangent(np.asarray(p_waypoint) - np.asarray(p_tcp), R_base_tcp)
    t = math.sqrt(float(np.dot(dp, dp)))
    if t < 1e-12:
        return TangentStep(np.zeros(3), t)
    s_c = min(t / max(loop_mean_s, 1e-6), speed_m_s)
    return TangentStep(dp * (s_c / t), t)


def along_track_distance(p_tcp: ArrayLike, p_waypoint: ArrayLike, velocity: ArrayLike) -> float:
    """``q = (P_{t+1} − P_r) · v / |v|`` [m] (Eq. 4.4): signed distance left along the motion.

    Returns inf for a zero velocity (no direction yet).
    """
    v = np.asarray(velocity, dtype=np.float64)
    n = math.sqrt(float(np.dot(v, v)))
    if n < 1e-12:
        return float("inf")
    return float(np.dot(np.asarray(p_waypoint) - np.asarray(p_tcp), v) / n)


def waypoint_reached(distance_m: float, along_m: float, stop_radius_m: float) -> bool:
    """Reached when the in-plane distance is within the stop radius, or it was passed.

    Args:
        distance_m: In-plane distance |dP_proj| [m].
        along_m: Along-track distance q of Eq. 4.4 [m] (≤ 0 once passed).
        stop_radius_m: Stop radius r [m].
    """
    return distance_m < stop_radius_m or along_m < 0.0
