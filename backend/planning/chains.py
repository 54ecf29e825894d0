"""Alg. 3's greedy chains: starts, the step table and chains from many starts at once.

Owns NextBestConfig (:func:`_nearest`, :class:`StepTable`), :func:`greedy_chains` (from
every start configuration k the chain steps greedily to the nearest free configuration of
the next waypoint; a step held to the threshold L that is longer breaks it; GenCount(k)
counts the waypoints reached and Cost(k) sums the joint-space steps), and the operator's
start strategies (:func:`start_order`, :func:`choose_start`). Configurations are (6,)
joint angles [rad]; a waypoint has up to 8 analytic IK branches.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from backend.core.arrays import F64
from backend.robot import UR10E, RobotDescription

from .errors import PlanInputError

Strategy = Literal["closest", "longest", "shortest"]
STRATEGIES: tuple[str, ...] = ("closest", "longest", "shortest")


@dataclass(frozen=True)
class StartCandidate:
    """One start configuration of Alg. 3 and its chain.

    Attributes:
        q: (6,) start configuration [rad].
        branch: IK branch index (0–7).
        gen_count: Waypoints its greedy chain reaches (the start included).
        cost: Summed joint-space step length of the chain [rad].
    """

    q: F64
    branch: int
    gen_count: int
    cost: float


def _nearest(cands: F64, ref: F64, robot: RobotDescription) -> F64:
    """NextBestConfig: for each reference (K, 6) the nearest of the candidates (K|1, B, 6).

    Each joint takes the ±2π wrap of the candidate closest to the reference (the
    squared distance is separable), inside the joint ranges; a slight pull toward zero
    breaks the tie of a π turn so a wrist does not wind up against its range turn after
    turn. NaN candidates never win; a row with no candidate is NaN.
    """
    two_pi = 2.0 * np.pi
    c = cands if cands.ndim == 3 else cands[None]
    w = c - ref[:, None]  # (K, B, 6)
    w -= two_pi * np.round(w * (1.0 / two_pi))
    lo = robot.q_min - 1e-12 - ref[:, None]
    hi = robot.q_max + 1e-12 - ref[:, None]
    best = np.full(w.shape, np.inf)
    out = np.full(w.shape, np.nan)
    for off in (0.0, -two_pi, two_pi):
        step = w + off
        q = ref[:, None] + step
        score = step * step + 1e-2 * q * q
        score[(step < lo) | (step > hi)] = np.inf
        better = score < best
        best[better] = score[better]
        out[better] = q[better]
    total = best.sum(axis=2)  # inf where a joint has no wrap in range or NaN
    total[~np.isfinite(total)] = np.inf
    k = np.argmin(total, axis=1)
    rows = np.arange(ref.shape[0])
    res = out[rows, k]
    res[~np.isfinite(total[rows, k])] = np.nan
    return np.asarray(res)


@dataclass(frozen=True)
class StepTable:
    """NextBestConfig of every branch at every waypoint, precomputed for all waypoints.

    From branch i at waypoint p (its configuration in any ±2π wrap), the nearest free
    configuration of waypoint p + 1 is branch ``next[p, i]``, reached by the joint step
    ``delta[p, i]`` (each joint's difference wrapped into (−π, π]: the wrap of every joint
    chosen independently, as the squared distance is separable) of length ``length[p, i]``.
    The wrap an actual chain is in only matters for the joint ranges, which
    :func:`greedy_chains` checks on the accumulated configurations.

    Attributes:
        next: (M − 1, 8) int64.
        delta: (M − 1, 8, 6) [rad].
        length: (M − 1, 8) Euclidean step [rad]; inf where branch i is not free at p or
            no branch is free at p + 1.
    """

    next: NDArray[np.int64]
    delta: F64
    length: F64

    @classmethod
    def build(cls, q_sets: F64, free: NDArray[np.bool_]) -> StepTable:
        """From the IK branches (M, 8, 6) (NaN where absent) and their freedom (M, 8)."""
        two_pi = 2.0 * np.pi
        w = q_sets[1:, None, :, :] - q_sets[:-1, :, None, :]  # (M-1, i, j, 6)
        w -= two_pi * np.round(w * (1.0 / two_pi))
        d2 = np.einsum("pijk,pijk->pij", w, w)
        ok = free[:-1, :, None] & free[1:, None, :] & np.isfinite(d2)
        d2 = np.where(ok, d2, np.inf)
        nxt = np.argmin(d2, axis=2)
        best = np.take_along_axis(d2, nxt[..., None], axis=2)[..., 0]
        delta = np.take_along_axis(w, nxt[..., None, None], axis=2)[:, :, 0]
        return cls(nxt.astype(np.int64), delta, np.sqrt(best))


def branch_of(q: F64, q_set: F64) -> NDArray[np.int64]:
    """(K,) the branch (of the 8 in ``q_set`` (8, 6)) each configuration (K, 6) is a ±2π
    wrap of; −1 where none is."""
    two_pi = 2.0 * np.pi
    w = q[:, None, :] - q_set[None]
    w -= two_pi * np.round(w * (1.0 / two_pi))
    err = np.max(np.abs(w), axis=2)
    err = np.where(np.isfinite(err), err, np.inf)
    b = np.argmin(err, axis=1)
    return np.where(err[np.arange(q.shape[0]), b] < 1e-7, b, -1).astype(np.int64)


def greedy_chains(
    q_sets: F64,
    free: NDArray[np.bool_],
    starts: F64,
    jump_threshold: float,
    *,
    held: NDArray[np.bool_] | None = None,
    robot: RobotDescription = UR10E,
    table: StepTable | None = None,
    block: int = 256,
) -> tuple[NDArray[np.int64], F64, F64]:
    """Alg. 3 chains from many starts at once.

    Args:
        q_sets: (M, 8, 6) IK branches per waypoint (NaN where absent).
        free: (M, 8) collision-free branches.
        starts: (K, 6) start configurations at waypoint 0 (wraps of free branches).
        jump_threshold: L, the largest joint-space step (Euclidean) [rad].
        held: (M,) True where the step into waypoint p is made in contact and is held to
            L; False for steps into a segment reached by a lift (the arm may turn in
            the air). Default: every step held.
        robot: Supplies the joint ranges the accumulated configurations must keep.
        table: :class:`StepTable` of ``q_sets``/``free`` (built when not given).
        block: Waypoints followed per vectorised pass (chains that all broke end it).

    Returns:
        GenCount (K,), Cost (K,) [rad], and the chains (K, M, 6) (NaN after each
        chain's break).
    """
    M = q_sets.shape[0]
    K = starts.shape[0]
    tab = table if table is not None else StepTable.build(q_sets, free)
    hold = np.ones(M, dtype=bool) if held is None else np.asarray(held, dtype=bool)
    gen = np.ones(K, dtype=np.int64)
    cost = np.zeros(K)
    paths = np.full((K, M, 6), np.nan)
    paths[:, 0] = starts
    b = branch_of(starts, q_sets[0])
    if np.any(b < 0) or not np.all(free[0, np.maximum(b, 0)]):
        raise PlanInputError("every start must be a wrap of a free branch of waypoint 0")
    alive = np.arange(K)
    cur_b, cur_q = b.copy(), starts.copy()
    p0 = 0
    lo, hi = robot.q_min - 1e-9, robot.q_max + 1e-9
    while alive.size and p0 < M - 1:
        p1 = min(p0 + block, M - 1)
        n = p1 - p0
        B = np.empty((alive.size, n + 1), dtype=np.int64)
        B[:, 0] = cur_b[alive]
        for j in range(n):
            B[:, j + 1] = tab.next[p0 + j, B[:, j]]
        rows = np.arange(p0, p1)[None, :]
        length = tab.length[rows, B[:, :-1]]  # (A, n)
        X = cur_q[alive, None, :] + np.cumsum(tab.delta[rows, B[:, :-1]], axis=1)
        out = np.any((lo > X) | (hi < X), axis=2)
        bad = ~np.isfinite(length) | out | ((length > jump_threshold) & hold[None, p0 + 1 : p1 + 1])
        first_bad = np.where(bad.any(axis=1), np.argmax(bad, axis=1), n)
        for a, k in enumerate(alive):
            m = int(first_bad[a])
            paths[k, p0 + 1 : p0 + 1 + m] = X[a, :m]
            gen[k] += m
            cost[k] += float(length[a, :m].sum())
            if m == n:
                cur_b[k], cur_q[k] = B[a, n], X[a, n - 1]
        alive = alive[first_bad == n]
        p0 = p1
    return gen, cost, paths


def choose_start(candidates: list[StartCandidate], strategy: str, q_current: F64 | None) -> int:
    """Index of the start the strategy picks.

    ``closest``: nearest to the current configuration (ties: longer chain).
    ``longest``: the largest GenCount (ties: nearest to the current configuration).
    ``shortest``: the least Cost among the starts with the largest GenCount.
    """
    return int(start_order(candidates, strategy, q_current)[0])


def start_order(
    candidates: list[StartCandidate], strategy: str, q_current: F64 | None
) -> NDArray[np.int64]:
    """Every candidate's index in the strategy's order of preference."""
    if strategy not in STRATEGIES:
        raise PlanInputError(
            f"strategy must be one of {', '.join(STRATEGIES)}, got {strategy!r}", field="strategy"
        )
    gen = np.array([c.gen_count for c in candidates])
    cost = np.array([c.cost for c in candidates])
    ref = np.zeros(6) if q_current is None else np.asarray(q_current, dtype=np.float64)
    dist = np.array([np.linalg.norm(c.q - ref) for c in candidates])
    if strategy == "closest":
        return np.lexsort((-gen, dist))
    if strategy == "longest":
        return np.lexsort((cost, dist, -gen))
    return np.lexsort((dist, cost, -gen))


def _starts(
    qs: F64, fs: NDArray[np.bool_], ref: F64 | None, robot: RobotDescription, *, canonical: bool
) -> tuple[F64, NDArray[np.int64]]:
    """Start configurations at one waypoint: each free branch in the wrap nearest ``ref``
    (and in its canonical wrap), deduplicated; with their branch indices."""
    branches = np.nonzero(fs)[0]
    canon = qs[branches]
    rows, src = [], []
    if canonical or ref is None:
        rows.append(canon)
        src.append(branches)
    if ref is not None:
        near = _nearest(canon[:, None, :], np.repeat(ref[None], branches.size, axis=0), robot)
        ok = np.all(np.isfinite(near), axis=1)
        rows.append(near[ok])
        src.append(branches[ok])
    starts = np.concatenate(rows)
    b = np.concatenate(src)
    _, uniq = np.unique(np.round(starts, 12), axis=0, return_index=True)
    uniq = np.sort(uniq)
    return starts[uniq], b[uniq]
