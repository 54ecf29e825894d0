"""Joint angles modulo 2π: wrapping, the ±2π equivalents within the joint ranges and the
solution nearest a reference.

Owns :func:`wrap_to_pi`, :func:`expand_wraps` and :func:`nearest_solution`.
Configurations are (6,) joint angles [rad].
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from backend.core.arrays import F64

from .description import UR10E, RobotDescription
from .errors import RobotError

_TWO_PI = 2.0 * np.pi
_INV_TWO_PI = 1.0 / _TWO_PI
# A wrap this close outside a joint range counts as inside (and is clamped onto it) [rad].
_RANGE_TOL = 1e-12


def wrap_to_pi(q: ArrayLike) -> F64:
    """Angles wrapped into (-π, π] [rad] (see :func:`_wrap_inplace`)."""
    q = np.asarray(q, dtype=np.float64)
    out: F64 = np.minimum(q + _TWO_PI * np.floor((np.pi - q) * _INV_TWO_PI), np.pi)
    return out


def _wrap_inplace(x: F64) -> None:
    """Wrap angles into (-π, π] in place: ``x += 2π·⌊(π - x) / 2π⌋``.

    Where ``(π - x) / 2π`` rounds up onto an integer (x a few ulp above -π) the sum lands a
    few ulp above π; the same angle to that rounding is π.
    """
    k = np.subtract(np.pi, x)
    np.multiply(k, _INV_TWO_PI, out=k)
    np.floor(k, out=k)
    np.multiply(k, _TWO_PI, out=k)
    np.add(x, k, out=x)
    np.minimum(x, np.pi, out=x)


def expand_wraps(
    q: ArrayLike, *, robot: RobotDescription = UR10E, return_index: bool = False
) -> F64 | tuple[F64, NDArray[np.intp]]:
    """Every ±2π-equivalent of each configuration that lies within the joint limits.

    A wrap counts as within a limit up to 1e-12 rad of rounding and is then clamped onto it,
    so every returned angle lies in ``[q_min, q_max]`` exactly (the elbow of a UR10e in
    [-π, π]).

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
        ok = (allq[:, j] >= robot.q_min[j] - _RANGE_TOL) & (
            allq[:, j] <= robot.q_max[j] + _RANGE_TOL
        )
        rows, src = allq[ok], alls[ok]
    order = np.argsort(src, kind="stable")
    rows, src = np.clip(rows[order], robot.q_min, robot.q_max), src[order]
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
    joint is chosen independently, then the best branch. Only wraps within the joint ranges
    are candidates (up to 1e-12 rad of rounding, then clamped onto the range), so the
    result lies in ``[q_min, q_max]`` exactly.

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
    inside = (cand >= robot.q_min[:, None] - _RANGE_TOL) & (
        cand <= robot.q_max[:, None] + _RANGE_TOL
    )
    dist = np.where(inside, (cand - ref[..., None]) ** 2, np.inf)
    k = np.argmin(dist, axis=-1)
    best = np.take_along_axis(cand, k[..., None], axis=-1)[..., 0]  # (..., M, 6)
    cost = np.sum(w * np.take_along_axis(dist, k[..., None], axis=-1)[..., 0], axis=-1)
    cost = np.where(np.isfinite(cost), cost, np.inf)  # NaN rows never win
    m = np.argmin(cost, axis=-1)
    out = np.take_along_axis(best, m[..., None, None], axis=-2)[..., 0, :]
    none = ~np.isfinite(np.min(cost, axis=-1))
    out = np.where(none[..., None], np.nan, np.clip(out, robot.q_min, robot.q_max))
    return out
