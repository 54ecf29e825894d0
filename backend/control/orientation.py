"""Laser-plane orientation correction (thesis Eq. 4.2, SPEC §5.6).

Three laser points on the surface give the local tangent plane; the rotation that
turns the tool's z onto the plane's inward normal with the least motion is the target
``R_s``; the correction is ``ω = log(R_s R_rᵀ)`` and the commanded angular velocity
``ω̂ = gain · ω / (t̄ + σ_t)`` with the mean and standard deviation of past loop times.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from backend.core.transforms import so3_exp, so3_log

F64 = NDArray[np.float64]


def cross3(a: F64, b: F64) -> F64:
    """Cross product of two 3-vectors (np.cross costs ~10 µs a call; this ~1 µs)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def laser_plane_normal_tcp(points_tcp: ArrayLike) -> F64 | None:
    """Outward surface normal (3,) in the tcp frame from three laser points.

    The normal is oriented against tool z (it points from the part back to the tool),
    the sign rule of thesis Eq. 3.2.

    Args:
        points_tcp: (3, 3) hit points in the tcp frame [m]; NaN rows for no return.

    Returns:
        Unit normal (3,), or None with fewer than 3 valid, non-collinear points.
    """
    p = np.asarray(points_tcp, dtype=np.float64)
    if p.shape != (3, 3) or not np.all(np.isfinite(p)):
        return None
    n = cross3(p[1] - p[0], p[2] - p[0])
    norm = math.sqrt(float(np.dot(n, n)))
    if norm < 1e-9:
        return None
    n /= norm
    if n[2] > 0.0:
        n = -n
    return n


def minimal_rotation(a: ArrayLike, b: ArrayLike) -> F64:
    """The rotation (3, 3) of least angle taking unit vector ``a`` onto unit vector ``b``."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    axis = np.cross(a, b)
    s = math.sqrt(float(np.dot(axis, axis)))
    c = float(np.clip(np.dot(a, b), -1.0, 1.0))
    if s < 1e-12:
        if c > 0.0:
            return np.eye(3)
        # Antiparallel: any perpendicular axis works.
        perp = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(perp) < 1e-6:
            perp = np.cross(a, [0.0, 1.0, 0.0])
        return so3_exp(np.pi * perp / np.linalg.norm(perp))
    return so3_exp(axis / s * np.arctan2(s, c))


def surface_rotation(R_base_tcp: ArrayLike, normal_tcp: ArrayLike) -> F64:
    """Target tool orientation ``R_s`` (3, 3): tool z along the inward normal, yaw kept.

    Args:
        R_base_tcp: Current tool orientation ``R_r`` (3, 3).
        normal_tcp: Outward surface normal (3,) in the tcp frame.
    """
    R_r = np.asarray(R_base_tcp, dtype=np.float64)
    z_target = -(R_r @ np.asarray(normal_tcp, dtype=np.float64))
    return minimal_rotation(R_r[:, 2], z_target) @ R_r


def normal_correction(R_base_tcp: ArrayLike, normal_tcp: ArrayLike) -> F64:
    """``ω = log(R_s R_rᵀ)`` (3,) [rad] for ``R_s = surface_rotation(R_r, n)`` in closed form.

    ``R_s R_rᵀ`` is the least rotation taking tool z onto the inward normal, so its log is
    ``atan2(|z × z_d|, z·z_d) · (z × z_d)/|z × z_d|`` (no matrix exp/log per loop).
    """
    R_r = np.asarray(R_base_tcp, dtype=np.float64)
    z = R_r[:, 2]
    z_d = -(R_r @ np.asarray(normal_tcp, dtype=np.float64))
    axis = cross3(z, z_d)
    s = float(np.sqrt(axis @ axis))
    if s < 1e-12:
        return (
            np.zeros(3)
            if z @ z_d > 0.0
            else orientation_error(surface_rotation(R_r, normal_tcp), R_r)
        )
    return np.asarray(axis * (np.arctan2(s, float(z @ z_d)) / s), dtype=np.float64)


def orientation_error(R_s: ArrayLike, R_r: ArrayLike) -> F64:
    """``ω = log(R_s R_rᵀ)`` (3,) in base axes [rad] (Eq. 4.2a)."""
    return so3_log(np.asarray(R_s, dtype=np.float64) @ np.asarray(R_r, dtype=np.float64).T)


def damped_angular_velocity(
    omega: ArrayLike,
    loop_mean_s: float,
    loop_std_s: float,
    *,
    gain: float = 0.5,
    max_rate_rad_s: float = 1.0,
) -> F64:
    """``ω̂ = gain · ω / (t̄ + σ_t)`` (3,) [rad/s], clipped to ``max_rate_rad_s``.

    Args:
        omega: Orientation error (3,) [rad].
        loop_mean_s: Mean past loop time t̄ [s].
        loop_std_s: Standard deviation σ_t of past loop times [s].
        gain: Damping factor (thesis: 0.5).
        max_rate_rad_s: Limit on the magnitude [rad/s].
    """
    w = gain * np.asarray(omega, dtype=np.float64) / max(loop_mean_s + loop_std_s, 1e-6)
    mag = float(np.sqrt(w @ w))
    if mag > max_rate_rad_s:
        w *= max_rate_rad_s / mag
    return np.asarray(w, dtype=np.float64)
