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
No Python loop over poses: every step is a numpy expression on (N, 2[, 2[, 2]]) arrays.
"""

from __future__ import annotations

import itertools
from enum import IntEnum
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from backend.core.transforms import invert_T

from .description import UR10E, RobotDescription
from .errors import RobotError
from .tool import ToolCalibration, load_tool_calibration

F64 = NDArray[np.float64]

N_BRANCHES = 8
_TWO_PI = 2.0 * np.pi
# Rounding slack for "just reachable" poses; the FK error it allows is < 1e-10 m.
_REACH_SLACK = 1e-10
# Below this |sin θ5| the wrist is exactly singular and θ6 is set to 0.
_WRIST_EXACT = 1e-12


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


def wrap_to_pi(q: ArrayLike) -> F64:
    """Angles wrapped into (-π, π] [rad]."""
    q = np.asarray(q, dtype=np.float64)
    return np.pi - np.mod(np.pi - q, _TWO_PI)


def _as_pose_batch(T: ArrayLike) -> F64:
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
        by :func:`backend.robot.kinematics.fk` to ~1e-12.
    """
    T = _as_pose_batch(T_base_flange)
    d1, d4, d5, d6 = (float(robot.d[i]) for i in (0, 3, 4, 5))
    a2, a3 = float(robot.a[1]), float(robot.a[2])
    x6, y6, z6, p = T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3]
    n = T.shape[0]

    # 1. shoulder (N, 2)
    p05 = p - d6 * z6
    disc = p05[:, 0] ** 2 + p05[:, 1] ** 2 - d4**2
    reach_shoulder = disc >= -_REACH_SLACK
    root = np.sqrt(np.maximum(disc, 0.0))
    psi = np.arctan2(p05[:, 1], p05[:, 0])
    sign2 = np.array([1.0, -1.0])
    th1 = psi[:, None] + np.arctan2(d4, sign2[None, :] * root[:, None])
    s1, c1 = np.sin(th1), np.cos(th1)

    # 2. wrist (N, 2, 2): z1 = (s1, -c1, 0) seen from the flange is (c6 s5, -s6 s5, c5)
    def comp(v: F64) -> F64:  # v · z1 for each shoulder branch
        return v[:, 0, None] * s1 - v[:, 1, None] * c1

    zx, zy, c5 = comp(x6), comp(y6), np.clip(comp(z6), -1.0, 1.0)
    s5_abs = np.hypot(zx, zy)
    s5 = sign2[None, None, :] * s5_abs[:, :, None]
    th5 = np.arctan2(s5, c5[:, :, None])
    c5b = np.broadcast_to(c5[:, :, None], s5.shape)
    th6 = np.arctan2(-sign2[None, None, :] * zy[:, :, None], sign2[None, None, :] * zx[:, :, None])
    exact = s5_abs < _WRIST_EXACT
    if np.any(exact):
        th6 = np.where(
            exact[:, :, None],
            _th6_at_wrist_singularity(p05, x6, y6, s1, c1, robot)[:, :, None],
            th6,
        )
    s6, c6 = np.sin(th6), np.cos(th6)

    # 3. planar 2R on frame 4's origin, then θ4 from x4 (all (N, 2, 2, ...))
    def e(v: F64) -> F64:  # (N, 3) -> (N, 1, 1, 3)
        return v[:, None, None, :]

    S6, C6, S5, C5 = s6[..., None], c6[..., None], s5[..., None], c5b[..., None]
    p04 = e(p05) + d5 * (S6 * e(x6) + C6 * e(y6))
    x4 = C5 * C6 * e(x6) - C5 * S6 * e(y6) - S5 * e(z6)
    C1, S1 = c1[:, :, None], s1[:, :, None]
    px = p04[..., 0] * C1 + p04[..., 1] * S1
    py = p04[..., 2] - d1
    c3 = (px**2 + py**2 - a2**2 - a3**2) / (2.0 * a2 * a3)
    reach_elbow = np.abs(c3) <= 1.0 + _REACH_SLACK
    # |sin θ3| < tol ⇔ | |cos θ3| - 1 | ≲ tol²/2; measured on the unclipped value so a branch
    # that only just fails to exist still marks the pose as at the elbow singularity.
    near_elbow = np.abs(np.abs(c3) - 1.0) < max(0.5 * singular_tol**2, 1e-8)
    c3 = np.clip(c3, -1.0, 1.0)
    s3_abs = np.sqrt((1.0 - c3) * (1.0 + c3))
    s3 = sign2 * s3_abs[..., None]  # (N, 2, 2, 2)
    c3b = c3[..., None]
    th3 = np.arctan2(s3, c3b)
    th2 = np.arctan2(py, px)[..., None] - np.arctan2(a3 * s3, a2 + a3 * c3b)
    th234 = np.arctan2(x4[..., 2], x4[..., 0] * C1 + x4[..., 1] * S1)
    th4 = th234[..., None] - th2 - th3

    shape = (n, 2, 2, 2)
    q8: F64 = np.empty((*shape, 6))
    q8[..., 0] = th1[:, :, None, None]
    q8[..., 1] = th2
    q8[..., 2] = th3
    q8[..., 3] = th4
    q8[..., 4] = th5[..., None]
    q8[..., 5] = th6[..., None]
    q: F64 = wrap_to_pi(q8).reshape(n, N_BRANCHES, 6)

    valid = np.broadcast_to(
        reach_shoulder[:, None, None, None] & reach_elbow[..., None], shape
    ).reshape(n, N_BRANCHES)
    if np.any(robot.q_min > -np.pi) or np.any(robot.q_max < np.pi):
        valid &= np.all((q >= robot.q_min) & (q <= robot.q_max), axis=-1)
    q[~valid] = np.nan

    # Near a singularity the branch structure itself is ill-conditioned (a branch may
    # vanish through rounding), so the pose status also counts branches that do not exist.
    near = reach_shoulder[:, None, None, None] & (
        (root[:, None, None, None] < singular_tol)
        | (s5_abs[:, :, None, None] < singular_tol)
        | (reach_elbow & (s3_abs < singular_tol))[..., None]
        | near_elbow[..., None]
    )
    near = np.broadcast_to(near, shape).reshape(n, N_BRANCHES)
    singular = near & valid
    status = np.full(n, IKStatus.OK, dtype=np.int8)
    status[near.any(axis=1)] = IKStatus.SINGULAR
    status[~valid.any(axis=1)] = IKStatus.UNREACHABLE
    return IKResult(q=q, valid=valid, status=status, singular=singular)


def _th6_at_wrist_singularity(
    p05: F64, x6: F64, y6: F64, s1: F64, c1: F64, robot: RobotDescription
) -> F64:
    """θ6 (N, 2) for an exact wrist singularity, where only θ4 + θ6 is determined.

    The wrist-1 centre then lies on a circle of radius d5 about ``p05`` in the arm plane;
    pick the θ6 that puts it at the distance from the shoulder where the elbow is at 90°
    (``|P|² = a2² + a3²``), so the arm subproblem is as well-conditioned as possible.
    """
    d1, d5 = float(robot.d[0]), float(robot.d[4])
    a2, a3 = float(robot.a[1]), float(robot.a[2])

    def plane(v: F64, z0: float = 0.0) -> tuple[F64, F64]:
        return v[:, 0, None] * c1 + v[:, 1, None] * s1, v[:, 2, None] - z0 + 0 * c1

    P = plane(p05, d1)
    u, v = plane(x6), plane(y6)
    Pu = P[0] * u[0] + P[1] * u[1]
    Pv = P[0] * v[0] + P[1] * v[1]
    A = P[0] ** 2 + P[1] ** 2 + d5**2
    B = 2.0 * d5 * np.hypot(Pu, Pv)
    phi = np.arctan2(Pu, Pv)
    ratio = np.divide(a2**2 + a3**2 - A, B, out=np.zeros_like(B), where=B > 1e-12)
    return phi + np.arccos(np.clip(ratio, -1.0, 1.0))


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


def expand_wraps(
    q: ArrayLike, *, robot: RobotDescription = UR10E, return_index: bool = False
) -> F64 | tuple[F64, NDArray[np.intp]]:
    """Every ±2π-equivalent of each configuration that lies within the joint limits.

    Args:
        q: Configurations (M, 6) [rad]; rows containing NaN are dropped.
        robot: Supplies the joint limits.
        return_index: Also return, for every output row, the index of its source row.

    Returns:
        Configurations (K, 6), grouped by source row (the source itself first when it is
        within limits); with ``return_index`` also the source indices (K,).
    """
    qa = np.asarray(q, dtype=np.float64).reshape(-1, 6)
    keep = np.all(np.isfinite(qa), axis=1)
    rows, src = qa[keep], np.flatnonzero(keep)
    for j in range(6):
        cand = [rows.copy() for _ in range(3)]
        cand[1][:, j] -= _TWO_PI
        cand[2][:, j] += _TWO_PI
        allq = np.concatenate(cand)
        alls = np.concatenate([src, src, src])
        ok = (allq[:, j] >= robot.q_min[j] - 1e-12) & (allq[:, j] <= robot.q_max[j] + 1e-12)
        rows, src = allq[ok], alls[ok]
    order = np.argsort(src, kind="stable")
    rows, src = rows[order], src[order]
    return (rows, src) if return_index else rows


def nearest_solution(
    solutions: ArrayLike,
    q_ref: ArrayLike,
    *,
    robot: RobotDescription = UR10E,
    weights: ArrayLike | None = None,
) -> F64:
    """The branch and ±2π wrap of each joint closest to a reference configuration.

    The (weighted) squared joint distance is separable per joint, so the best wrap of every
    joint is chosen independently, then the best branch.

    Args:
        solutions: Candidate configurations (..., M, 6) [rad], NaN rows ignored — e.g.
            ``IKResult.q`` (N, 8, 6).
        q_ref: Reference configurations (..., 6) broadcastable to the leading dims.
        robot: Supplies the joint limits.
        weights: Per-joint weights (6,) of the squared distance; default all ones.

    Returns:
        Closest configurations (..., 6); NaN rows where no candidate exists.
    """
    sol = np.asarray(solutions, dtype=np.float64)
    if sol.shape[-1] != 6 or sol.ndim < 2:
        raise RobotError(f"solutions must have shape (..., M, 6), got {sol.shape}")
    ref = np.asarray(q_ref, dtype=np.float64)[..., None, :]
    w = np.ones(6) if weights is None else np.asarray(weights, dtype=np.float64)
    offsets = np.array([0.0, -_TWO_PI, _TWO_PI])
    cand = sol[..., None] + offsets  # (..., M, 6, 3)
    inside = (cand >= robot.q_min[:, None] - 1e-12) & (cand <= robot.q_max[:, None] + 1e-12)
    dist = np.where(inside, (cand - ref[..., None]) ** 2, np.inf)
    k = np.argmin(dist, axis=-1)
    best = np.take_along_axis(cand, k[..., None], axis=-1)[..., 0]  # (..., M, 6)
    cost = np.sum(w * np.take_along_axis(dist, k[..., None], axis=-1)[..., 0], axis=-1)
    cost = np.where(np.isfinite(cost), cost, np.inf)  # NaN rows never win
    m = np.argmin(cost, axis=-1)
    out = np.take_along_axis(best, m[..., None, None], axis=-2)[..., 0, :]
    none = ~np.isfinite(np.min(cost, axis=-1))
    out = np.where(none[..., None], np.nan, out)
    return out


def branch_labels() -> list[str]:
    """Human-readable names of the 8 branches in index order."""
    return [
        f"shoulder{'+-'[i]} wrist{'+-'[j]} elbow{'+-'[k]}"
        for i, j, k in itertools.product(range(2), repeat=3)
    ]
