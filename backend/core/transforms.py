"""Rigid-body transforms on plain arrays.

Conventions (SPEC §3): ``T_a_b`` is the pose of frame b expressed in frame a, a
(4, 4) homogeneous matrix that maps points from b to a. Quaternions are wxyz.
All functions accept a leading batch dimension where the docstring says ``(..., 4, 4)``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from backend.core.arrays import F64


def make_T(R: ArrayLike, p: ArrayLike) -> F64:
    """Homogeneous transform from rotation (..., 3, 3) and translation (..., 3)."""
    R_a = np.asarray(R, dtype=np.float64)
    p_a = np.asarray(p, dtype=np.float64)
    shape = np.broadcast_shapes(R_a.shape[:-2], p_a.shape[:-1])
    T = np.zeros((*shape, 4, 4))
    T[..., :3, :3] = R_a
    T[..., :3, 3] = p_a
    T[..., 3, 3] = 1.0
    return T


def invert_T(T: ArrayLike) -> F64:
    """Inverse of rigid transforms (..., 4, 4) without a general matrix inverse."""
    T_a = np.asarray(T, dtype=np.float64)
    R = T_a[..., :3, :3]
    Rt = np.swapaxes(R, -1, -2)
    p = T_a[..., :3, 3]
    return make_T(Rt, -np.einsum("...ij,...j->...i", Rt, p))


def transform_points(T_a_b: ArrayLike, p_b: ArrayLike) -> F64:
    """Map points (N, 3) from frame b to frame a with ``T_a_b`` (4, 4)."""
    T = np.asarray(T_a_b, dtype=np.float64)
    p = np.asarray(p_b, dtype=np.float64)
    return p @ T[:3, :3].T + T[:3, 3]


def rotate_vectors(T_a_b: ArrayLike, v_b: ArrayLike) -> F64:
    """Rotate direction vectors (N, 3) from frame b to frame a (no translation)."""
    T = np.asarray(T_a_b, dtype=np.float64)
    return np.asarray(v_b, dtype=np.float64) @ T[:3, :3].T


def skew(v: ArrayLike) -> F64:
    """Cross-product matrix (..., 3, 3) of vectors (..., 3)."""
    v_a = np.asarray(v, dtype=np.float64)
    S = np.zeros((*v_a.shape[:-1], 3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v_a[..., 2], v_a[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v_a[..., 2], -v_a[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v_a[..., 1], v_a[..., 0]
    return S


def so3_exp(omega: ArrayLike) -> F64:
    """Rotation matrices (..., 3, 3) from rotation vectors (..., 3) [rad] (Rodrigues)."""
    w = np.asarray(omega, dtype=np.float64)
    theta = np.linalg.norm(w, axis=-1)[..., None, None]
    K = skew(w)
    small = theta < 1e-8
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    eye = np.broadcast_to(np.eye(3), K.shape)
    R: F64 = eye + a * K + b * (K @ K)
    return R


def so3_log(R: ArrayLike) -> F64:
    """Rotation vectors (..., 3) [rad] of rotation matrices (..., 3, 3); angle in [0, π]."""
    R_a = np.asarray(R, dtype=np.float64)
    cos = np.clip((np.trace(R_a, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos)
    vee = np.stack(
        [
            R_a[..., 2, 1] - R_a[..., 1, 2],
            R_a[..., 0, 2] - R_a[..., 2, 0],
            R_a[..., 1, 0] - R_a[..., 0, 1],
        ],
        axis=-1,
    )
    sin = np.sin(theta)
    out = np.empty_like(vee)
    small = theta < 1e-6
    near_pi = (np.pi - theta) < 1e-4
    regular = ~small & ~near_pi
    out[regular] = (theta[regular] / (2.0 * sin[regular]))[..., None] * vee[regular]
    out[small] = 0.5 * vee[small]
    if np.any(near_pi):
        # Near π the antisymmetric part vanishes; recover the axis from R_a + I.
        Rp = R_a[near_pi]
        B = (Rp + np.eye(3)) / 2.0
        idx = np.argmax(np.diagonal(B, axis1=-2, axis2=-1), axis=-1)
        axis = B[np.arange(len(idx)), :, idx]
        axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
        sign = np.sign(np.einsum("ni,ni->n", axis, vee[near_pi]))
        sign[sign == 0] = 1.0
        out[near_pi] = axis * (sign * theta[near_pi])[..., None]
    return out


def quat_wxyz_from_matrix(R: ArrayLike) -> F64:
    """Unit quaternions (..., 4) wxyz with w >= 0 from rotation matrices (..., 3, 3)."""
    w = so3_log(R)
    angle = np.linalg.norm(w, axis=-1, keepdims=True)
    axis = np.divide(w, angle, out=np.zeros_like(w), where=angle > 1e-12)
    q = np.concatenate([np.cos(angle / 2.0), axis * np.sin(angle / 2.0)], axis=-1)
    return np.where(q[..., :1] < 0, -q, q)


def matrix_from_quat_wxyz(q: ArrayLike) -> F64:
    """Rotation matrices (..., 3, 3) from quaternions (..., 4) wxyz (normalised here)."""
    q_a = np.asarray(q, dtype=np.float64)
    q_a = q_a / np.linalg.norm(q_a, axis=-1, keepdims=True)
    w, x, y, z = q_a[..., 0], q_a[..., 1], q_a[..., 2], q_a[..., 3]
    R = np.empty((*q_a.shape[:-1], 3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - z * w)
    R[..., 0, 2] = 2 * (x * z + y * w)
    R[..., 1, 0] = 2 * (x * y + z * w)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - x * w)
    R[..., 2, 0] = 2 * (x * z - y * w)
    R[..., 2, 1] = 2 * (y * z + x * w)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def rpy_to_matrix(rpy: ArrayLike) -> F64:
    """Rotation (3, 3) from URDF roll-pitch-yaw [rad]: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = np.asarray(rpy, dtype=np.float64)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def matrix_to_rpy(R: ArrayLike) -> F64:
    """URDF roll-pitch-yaw [rad] of a rotation (3, 3); inverse of :func:`rpy_to_matrix`."""
    R_a = np.asarray(R, dtype=np.float64)
    pitch = np.arcsin(np.clip(-R_a[2, 0], -1.0, 1.0))
    if abs(np.cos(pitch)) > 1e-9:
        roll = np.arctan2(R_a[2, 1], R_a[2, 2])
        yaw = np.arctan2(R_a[1, 0], R_a[0, 0])
    else:  # gimbal lock: put everything in yaw
        roll = 0.0
        yaw = np.arctan2(-R_a[0, 1], R_a[1, 1])
    return np.array([roll, pitch, yaw])


def look_at(eye: ArrayLike, target: ArrayLike, up: ArrayLike = (0.0, 0.0, 1.0)) -> F64:
    """Pose ``T_world_camera`` (4, 4) of an optical camera (z forward, x right, y down).

    Args:
        eye: Camera centre (3,) in world [m].
        target: Point (3,) the optical axis passes through [m].
        up: World direction that should appear up in the image.
    """
    eye_a = np.asarray(eye, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - eye_a
    z /= np.linalg.norm(z)
    up_a = np.asarray(up, dtype=np.float64)
    x = np.cross(z, up_a)
    if np.linalg.norm(x) < 1e-9:  # looking along up_a: pick any perpendicular
        x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_T(np.stack([x, y, z], axis=1), eye_a)
