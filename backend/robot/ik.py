"""Analytic inverse kinematics of UR arms, vectorised over many poses.

The closed form follows the structure of the UR chain (joints 2, 3, 4 parallel):

1. Wrist point ``p05 = p - d6·z6``. Its component along the shoulder axis ``z1`` must be
   ``d4``: ``R sin(θ1 - ψ) = d4`` with ``R, ψ`` the polar coordinates of ``p05`` in the
   base xy-plane → two shoulder branches ``θ1 = ψ + atan2(d4, ±√(R² - d4²))``.
2. ``z1`` seen from the flange is ``(c6 s5, -s6 s5, c5)`` → ``θ5 = atan2(±|s5|, c5)``
   (two wrist branches) and ``θ6`` from the sign-corrected x/y components.
3. The planar 2R problem for ``θ2, θ3`` (two elbow branches) on the position of frame 4,
   and ``θ4 = θ234 - θ2 - θ3`` from the direction of ``x4``.

Branch index ``b = 4·i_shoulder + 2·i_wrist + i_elbow`` (``i = 0`` the ``+`` root).
No Python loop over poses: blocks of poses are solved by numpy expressions on
(2[, 2[, 2]], m) arrays that stay in cache, with 16 arctangents and 4 arccosines per pose
(the sign structure of the branches gives the rest) and no sin/cos.

This module owns the entry points (:func:`ik_flange`, :func:`ik_tcp`) and their result
(:class:`IKResult`, :class:`IKStatus`); the solve is :mod:`backend.robot.ik_solve`, the
joint wraps :mod:`backend.robot.wraps`.
"""

from __future__ import annotations

import itertools
from enum import IntEnum
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from backend.core.arrays import F64
from backend.core.transforms import invert_T

from .description import UR10E, RobotDescription
from .errors import RobotError
from .ik_solve import _params, _solve_block
from .tool import ToolCalibration, load_tool_calibration

N_BRANCHES = 8
"""Analytic IK branches per pose."""
# Poses per block: the block's temporaries stay in cache (measured best of 1024-16384).
_CHUNK = 8192


class IKStatus(IntEnum):
    """Outcome of IK for one pose."""

    OK = 0
    """At least one solution and no returned solution is near a singularity."""
    UNREACHABLE = 1
    """No solution: the pose is outside the workspace (all branches NaN)."""
    SINGULAR = 2
    """Solutions exist, but at least one valid branch is within ``singular_tol`` of a
    wrist (sin θ5 = 0), elbow (sin θ3 = 0, arm stretched or folded) or shoulder
    (wrist point on the cylinder of radius d4 about joint 1) singularity."""


_OK = np.int8(IKStatus.OK)
_SINGULAR = np.int8(IKStatus.SINGULAR)


class IKResult(NamedTuple):
    """Solutions of :func:`ik_flange` for N poses.

    Attributes:
        q: Joint angles (N, 8, 6) [rad] in (-π, π]; NaN where a branch does not exist.
        valid: (N, 8) True where the branch exists (and is within joint limits).
        status: (N,) int8 :class:`IKStatus` codes.
        singular: (N, 8) True for valid branches near a singularity.
    """

    q: F64
    valid: NDArray[np.bool_]
    status: NDArray[np.int8]
    singular: NDArray[np.bool_]


def _as_pose_batch(T: ArrayLike) -> F64:
    """Poses (4, 4) or (N, 4, 4) as an (N, 4, 4) float array."""
    T = np.asarray(T, dtype=np.float64)
    if T.ndim == 2:
        T = T[None]
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise RobotError(f"poses must have shape (4, 4) or (N, 4, 4), got {T.shape}")
    return T


def ik_flange(
    T_base_flange: ArrayLike,
    *,
    robot: RobotDescription = UR10E,
    singular_tol: float = 1e-6,
) -> IKResult:
    """All analytic IK solutions for flange poses.

    Args:
        T_base_flange: Flange poses (N, 4, 4) or (4, 4) in the base frame [m].
        robot: Arm description (a UR-type chain: a1 = a4 = a5 = a6 = 0, d2 = d3 = 0).
        singular_tol: Threshold for the ``singular`` flag: ``|sin θ5|``, ``|sin θ3|`` and
            the wrist point's distance [m] from the shoulder-singular cylinder.

    Returns:
        :class:`IKResult` with 8 branches per pose. Each valid solution reproduces the pose
        by :func:`backend.robot.kinematics.fk` to ~1e-12 and lies within the joint ranges
        ``[robot.q_min, robot.q_max]``.
    """
    T = _as_pose_batch(T_base_flange)
    n = T.shape[0]
    q: F64 = np.empty((n, 2, 2, 2, 6))
    valid = np.empty((n, 2, 2, 2), dtype=np.bool_)
    singular = np.empty((n, 2, 2, 2), dtype=np.bool_)
    near = np.empty((n, 2, 2), dtype=np.bool_)
    for s in range(0, n, _CHUNK):
        e = min(n, s + _CHUNK)
        _solve_block(T[s:e], robot, singular_tol, q[s:e], valid[s:e], singular[s:e], near[s:e])
    qf = q.reshape(n, N_BRANCHES, 6)
    vf = valid.reshape(n, N_BRANCHES)
    sf = singular.reshape(n, N_BRANCHES)
    if _params(robot).narrow:
        vf &= np.all((qf >= robot.q_min) & (qf <= robot.q_max), axis=-1)
        sf &= vf
        np.copyto(qf, np.nan, where=~vf[..., None])
    # Near a singularity the branch structure itself is ill-conditioned (a branch may
    # vanish through rounding), so the pose status also counts branches that do not exist.
    status = np.where(near.reshape(n, 4).any(axis=1), _SINGULAR, _OK)
    status[~vf.any(axis=1)] = IKStatus.UNREACHABLE
    return IKResult(q=qf, valid=vf, status=status, singular=sf)


def ik_tcp(
    T_base_tcp: ArrayLike,
    tool: ToolCalibration | str = "cw_probe",
    *,
    robot: RobotDescription = UR10E,
    singular_tol: float = 1e-6,
) -> IKResult:
    """IK for tool-centre-point poses: :func:`ik_flange` of ``T_base_tcp · T_flange_tcp⁻¹``.

    Args:
        T_base_tcp: TCP poses (N, 4, 4) or (4, 4) in the base frame.
        tool: Tool calibration or its name/path.
        robot: Arm description.
        singular_tol: See :func:`ik_flange`.
    """
    cal = tool if isinstance(tool, ToolCalibration) else load_tool_calibration(tool)
    T = _as_pose_batch(T_base_tcp)
    return ik_flange(T @ invert_T(cal.T_flange_tcp), robot=robot, singular_tol=singular_tol)


def branch_labels() -> list[str]:
    """Human-readable names of the 8 branches in index order."""
    return [
        f"shoulder{'+-'[i]} wrist{'+-'[j]} elbow{'+-'[k]}"
        for i, j, k in itertools.product(range(2), repeat=3)
    ]
