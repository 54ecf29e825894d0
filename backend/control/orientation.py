"""Laser-plane orientation correction (thesis Eq. 4.2, SPEC §5.6).

Three laser points on the surface give the local tangent plane; the rotation that
turns the tool's z onto the plane's inward normal with the least motion is the target
``R_s``; the correction is ``ω = log(R_s R_rᵀ)`` and the commanded angular velocity
``ω̂ = gain · ω / (t̄ + σ_t)`` with the mean and standard deviation of past loop times.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from backend.core.arrays import F64
from backend.core.transforms import so3_exp, so3_log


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
    if p.shape != (3, 3):
        return None
    # Plain floats: this runs every control period on three points.
    (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = p.tolist()
    if not math.isfinite(a0 + a1 + a2 + b0 + b1 + b2 + c0 + c1 + c2):
        return None
    u0, u1, u2 = b0 - a0, b1 - a1, b2 - a2
    v0, v1, v2 = c0 - a0, c1 - a1, c2 - a2
    n0, n1, n2 = u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0
    norm = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    if norm < 1e-9:
        return None
    k = -1.0 / norm if n2 > 0.0 else 1.0 / norm
    return np.array([n0 * k, n1 * k, n2 * k])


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
    ``atan2(|z × z_d|, z·z_d) · (z × z_d)/|z × z_d|`` (no matrix exp/log per loop; plain
    floats, as it runs every control period).
    """
    R_r = np.asarray(R_base_tcp, dtype=np.float64)
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R_r.tolist()
    m0, m1, m2 = np.asarray(normal_tcp, dtype=np.float64).tolist()
    # z = R e_z, z_d = -R n (inward normal in base axes).
    z0, z1, z2 = r02, r12, r22
    d0 = -(r00 * m0 + r01 * m1 + r02 * m2)
    d1 = -(r10 * m0 + r11 * m1 + r12 * m2)
    d2 = -(r20 * m0 + r21 * m1 + r22 * m2)
    a0, a1, a2 = z1 * d2 - z2 * d1, z2 * d0 - z0 * d2, z0 * d1 - z1 * d0
    s = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    c = z0 * d0 + z1 * d1 + z2 * d2
    if s < 1e-12:
        return np.zeros(3) if c > 0.0 else orientation_error(surface_rotation(R_r, normal_tcp), R_r)
    k = math.atan2(s, c) / s
    return np.array([a0 * k, a1 * k, a2 * k])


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
    k = gain / max(loop_mean_s + loop_std_s, 1e-6)
    w0, w1, w2 = np.asarray(omega, dtype=np.float64).tolist()
    w0, w1, w2 = w0 * k, w1 * k, w2 * k
    mag = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    if mag > max_rate_rad_s:
        r = max_rate_rad_s / mag
        w0, w1, w2 = w0 * r, w1 * r, w2 * r
    return np.array([w0, w1, w2])
