"""Configuration-space pre-planning (thesis ch. 4.2.1, Alg. 3; SPEC §5.4).

For each waypoint pose p every analytic IK branch θ_p^i is found and kept when it is
collision-free: Ω_p. A waypoint whose Ω_p is empty at the planned tool yaw is tried at the
yaws turned by π, π/2 and −π/2 about the normal (a square probe face images the same
strip); a waypoint free at none of them is rejected (``unreachable`` when no branch exists,
``collision`` when all collide) and removed.

From every start configuration k ∈ Ω_0 (the free branches, in their canonical wrap and in
the wrap nearest the current configuration) the chain steps greedily to the nearest
configuration of Ω_{p+1} (NextBestConfig, the wrap of every joint chosen independently
within the joint ranges); a step held to the threshold L (one made in contact) that is
longer breaks the chain. GenCount(k) counts the waypoints reached and Cost(k) sums the
joint-space steps; the operator's strategy picks the first start.

A break does not end the plan: the chosen chain is checked (every in-contact step's
joint line with the contact patch moving with the tcp; every lift between segments as a
lift–move–descend transfer), and where it breaks — a step above L, a colliding step or
transfer — Alg. 3 is applied again to the rest from the free configurations of the next
waypoint (the longest chain, ties: the least joint motion), joined to the previous chain
by a reconfiguration transfer. Only waypoints with no free configuration, or that no
transfer reaches, are rejected.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from backend.core.transforms import invert_T
from backend.robot import UR10E, RobotDescription, ik_flange

from .collision import CollisionChecker
from .errors import NoPlanError, PlanInputError
from .motion import SPEED_SCALE, step_displacement
from .transfers import STANDOFF_FACTORS, Transfer, TransferKind, connect_lifts, free_lift

F64 = NDArray[np.float64]
Strategy = Literal["closest", "longest", "shortest"]
STRATEGIES: tuple[str, ...] = ("closest", "longest", "shortest")
YAW_ALTERNATIVES: tuple[float, ...] = (np.pi, 0.5 * np.pi, -0.5 * np.pi)
START_SKIP = 25
"""First waypoints left out, one by one, when no approach reaches any of their start
configurations, while ``START_BUDGET_S`` lasts: at most this many or half the
waypoints, whichever is more."""
START_BUDGET_S = 6.0
"""Time [s] the search for a first waypoint with an approach may take."""
BACKTRACK = 40
"""Waypoints a chain may give back to end where the arm can lift off for a transfer."""
"""Tool yaws [rad] about the normal tried for a waypoint blocked at its planned yaw."""


@dataclass(frozen=True)
class Rejection:
    """A waypoint left out of the plan.

    Attributes:
        index: Waypoint index in the raster path.
        reason: ``unreachable`` (no IK), ``collision`` (every configuration collides) or
            ``no_transfer`` (free, but no checked transfer, or for the first waypoints no
            approach, reaches it).
        detail: Human-readable cause (colliding bodies, what was tried).
    """

    index: int
    reason: str
    detail: str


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


@dataclass(frozen=True)
class Chain:
    """A run of consecutive kept waypoints planned by one Alg. 3 chain.

    Attributes:
        first: Position of its first waypoint in the kept waypoints.
        count: Number of waypoints.
        branch: IK branch of its first configuration.
        gen_count: GenCount of its start before the chain was checked.
        cost: Summed joint-space step length over its waypoints [rad].
    """

    first: int
    count: int
    branch: int
    gen_count: int
    cost: float


@dataclass(frozen=True)
class CSpacePlan:
    """Result of the pre-planning.

    Attributes:
        waypoint_index: (K,) raster waypoints in the plan, in order.
        joint_path: (K, 6) configuration at each of them [rad].
        tool_poses: (K, 4, 4) T_base_tcp at each of them (the raster pose, or the pose
            turned about the normal where the planned yaw was blocked).
        candidates: Every start of the first chain and its GenCount and Cost.
        chosen: Index of the chosen first start in ``candidates``.
        strategy: The start strategy used.
        rejected: Waypoints left out, with the reason.
        n_free: (M,) collision-free IK branches per raster waypoint at the planned yaw.
        chains: The chains, in order; together they hold every kept waypoint.
        transfers: Lift–move–descend transfers, in order (``before`` indexes the kept
            waypoints).
        stats: Counts and times of the stages.
    """

    waypoint_index: NDArray[np.int64]
    joint_path: F64
    tool_poses: F64
    candidates: tuple[StartCandidate, ...]
    chosen: int
    strategy: str
    rejected: tuple[Rejection, ...]
    n_free: NDArray[np.int64]
    chains: tuple[Chain, ...] = ()
    transfers: tuple[Transfer, ...] = ()
    stats: dict[str, float] = field(default_factory=dict)


def _rz(a: float) -> F64:
    T = np.eye(4)
    c, s = np.cos(a), np.sin(a)
    T[0, 0], T[0, 1], T[1, 0], T[1, 1] = c, -s, s, c
    return T


def collision_free_sets(
    T_base_tcp: ArrayLike,
    checker: CollisionChecker,
    *,
    robot: RobotDescription = UR10E,
) -> tuple[F64, NDArray[np.bool_], list[Rejection]]:
    """Ω_p for every waypoint: IK branches (M, 8, 6), which are free (M, 8), rejections.

    The tool's pose is fixed by the waypoint, so the tool is checked once per waypoint
    (with the contact patch around the waypoint left out); the arm once per branch.
    """
    T = np.asarray(T_base_tcp, dtype=np.float64).reshape(-1, 4, 4)
    T_flange = T @ invert_T(checker.tool.T_flange_tcp)
    ik = ik_flange(T_flange, robot=robot)
    q, valid = ik.q, ik.valid
    M = T.shape[0]
    tool = checker.check_tool(T_flange, patch_centers=T[:, :3, 3])
    arm_free = np.zeros((M, 8), dtype=bool)
    arm_body = np.full((M, 8), -1, dtype=np.int64)
    todo = valid & ~tool.collides[:, None]
    mi, bi = np.nonzero(todo)
    if mi.size:
        arm = checker.check(q[mi, bi], tool_env=False)
        arm_free[mi, bi] = ~arm.collides
        arm_body[mi, bi] = arm.body
    free = valid & arm_free & ~tool.collides[:, None]
    names = checker.body_names
    rejected = []
    for i in np.nonzero(~free.any(axis=1))[0]:
        if not valid[i].any():
            rejected.append(Rejection(int(i), "unreachable", "no inverse-kinematics solution"))
            continue
        bodies = set()
        if tool.collides[i]:
            bodies.add(names[int(tool.body[i])])
        bodies.update(names[int(b)] for b in arm_body[i][valid[i]] if b >= 0)
        rejected.append(
            Rejection(int(i), "collision", "every IK branch collides: " + ", ".join(sorted(bodies)))
        )
    return q, free, rejected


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


@dataclass
class _Steps:
    """How the executor gets from kept waypoint k − 1 to k (arrays over K, entry 0 unused).

    ``contact``: the step is made in contact (same segment, or a new segment whose start
    lies within the lift gap); the others are line transfers.
    """

    contact: NDArray[np.bool_]
    same_segment: NDArray[np.bool_]


def _classify(
    idx: NDArray[np.int64], seg: NDArray[np.int64], points: F64, lift_gap_m: float
) -> _Steps:
    same = np.r_[False, (np.diff(idx) == 1) & (np.diff(seg[idx]) == 0)]
    gap = np.r_[0.0, np.linalg.norm(np.diff(points[idx], axis=0), axis=1)]
    contact = same | (gap <= lift_gap_m)
    contact[0] = False
    return _Steps(contact=contact, same_segment=same)


def preplan(
    T_base_tcp: ArrayLike,
    checker: CollisionChecker,
    *,
    strategy: str = "longest",
    q_current: ArrayLike | None = None,
    jump_threshold: float = 0.5,
    segment: ArrayLike | None = None,
    lift_gap_m: float = 0.03,
    standoff_m: float = 0.02,
    contact_resolution_rad: float = 0.01,
    free_resolution_rad: float = 0.005,
    yaw_alternatives: bool = True,
    rrt_time_s: float = 0.5,
    rrt_budget_s: float = 5.0,
    seed: int = 0,
    accept_start: Callable[[F64, F64], bool] | None = None,
    robot: RobotDescription = UR10E,
    speed_scale: float = SPEED_SCALE,
) -> CSpacePlan:
    """Collision-free joint path over the waypoints: Alg. 3 chains joined by transfers.

    Args:
        T_base_tcp: (M, 4, 4) waypoint tool poses in execution order.
        checker: The collision checker of the capture's environment.
        strategy: ``closest``, ``longest`` or ``shortest`` (see :func:`choose_start`).
        q_current: (6,) the robot's configuration now (the capture pose) [rad].
        jump_threshold: L, the largest joint-space step in contact [rad].
        segment: (M,) raster segment of each waypoint.
        lift_gap_m: A new segment starting farther than this from the previous kept
            waypoint is reached by a transfer; nearer ones are slid to in contact.
        standoff_m: Transfer lift height [m] (raised where it is blocked).
        contact_resolution_rad: Check resolution of in-contact steps [rad].
        free_resolution_rad: Check resolution of transfers [rad].
        yaw_alternatives: Try :data:`YAW_ALTERNATIVES` for waypoints blocked at their yaw.
        rrt_time_s: RRT-Connect budget per transfer [s].
        rrt_budget_s: RRT-Connect budget for the whole plan [s].
        seed: Seed of RRT-Connect.
        accept_start: Called with a candidate first configuration (6,) [rad] and the
            first kept waypoint's tool pose (4, 4); the first candidate in the
            strategy's order that it accepts starts the plan (``make_plan`` passes "an
            approach to it exists"). Default: the first.
        robot: Arm description.
        speed_scale: Fraction of the joint limits the transfers are timed with.

    Raises:
        NoPlanError: when no waypoint has a collision-free configuration.
        PlanInputError: for an unknown strategy or a non-positive threshold.
    """
    if strategy not in STRATEGIES:
        raise PlanInputError(
            f"strategy must be one of {', '.join(STRATEGIES)}, got {strategy!r}", field="strategy"
        )
    if not jump_threshold > 0:
        raise PlanInputError(
            f"jump_threshold must be > 0 rad, got {jump_threshold}", field="jump_threshold"
        )
    t0 = time.perf_counter()
    T_all = np.asarray(T_base_tcp, dtype=np.float64).reshape(-1, 4, 4).copy()
    M = T_all.shape[0]
    seg_all = np.zeros(M, np.int64) if segment is None else np.asarray(segment, np.int64)
    q_sets, free, rejected = collision_free_sets(T_all, checker, robot=robot)
    n_free = free.sum(axis=1).astype(np.int64)
    if yaw_alternatives and rejected:
        rejected = _try_yaws(T_all, q_sets, free, rejected, checker, robot)
    t_sets = time.perf_counter()
    keep = np.nonzero(free.any(axis=1))[0]
    if keep.size == 0:
        reasons = sorted({r.reason for r in rejected})
        raise NoPlanError(f"no waypoint has a collision-free configuration ({', '.join(reasons)})")
    qc = None if q_current is None else np.asarray(q_current, dtype=np.float64).reshape(6)
    planner = _ChainPlanner(
        T=T_all[keep],
        qs=q_sets[keep],
        fs=free[keep],
        steps=_classify(keep, seg_all, T_all[:, :3, 3], lift_gap_m),
        checker=checker,
        L=float(jump_threshold),
        standoff_m=standoff_m,
        contact_res=contact_resolution_rad,
        free_res=free_resolution_rad,
        rrt_time_s=rrt_time_s,
        rrt_budget_s=rrt_budget_s,
        seed=seed,
        robot=robot,
        speed_scale=speed_scale,
    )
    planner.run(strategy, qc, accept_start)
    dropped = planner.dropped
    for k in np.nonzero(dropped)[0]:
        rejected.append(Rejection(int(keep[k]), "no_transfer", planner.drop_detail[int(k)]))
    rejected.sort(key=lambda r: r.index)
    kept = ~dropped
    new_pos = np.cumsum(kept) - 1
    chains = tuple(
        Chain(int(new_pos[c.first]), c.count, c.branch, c.gen_count, c.cost) for c in planner.chains
    )
    transfers = tuple(
        Transfer(int(new_pos[t.before]), t.kind, t.standoff_m, t.path, t.times, t.used_rrt)
        for t in planner.transfers
    )
    stats = dict(planner.stats)
    stats["sets_ms"] = 1e3 * (t_sets - t0)
    stats["chains_ms"] = 1e3 * (time.perf_counter() - t_sets)
    return CSpacePlan(
        waypoint_index=keep[kept].astype(np.int64),
        joint_path=planner.path[kept],
        tool_poses=T_all[keep][kept],
        candidates=tuple(planner.candidates),
        chosen=planner.chosen,
        strategy=strategy,
        rejected=tuple(rejected),
        n_free=n_free,
        chains=chains,
        transfers=transfers,
        stats=stats,
    )


def _try_yaws(
    T_all: F64,
    q_sets: F64,
    free: NDArray[np.bool_],
    rejected: list[Rejection],
    checker: CollisionChecker,
    robot: RobotDescription,
) -> list[Rejection]:
    """Turn blocked waypoints about their normal (in place); the still-blocked rejections.

    All alternative yaws of all blocked waypoints are checked in one batch; a waypoint
    takes its predecessor's yaw when that one was turned too and the yaw is free here
    (a run of turned waypoints stays one chain), else the first free yaw of
    :data:`YAW_ALTERNATIVES`.
    """
    idx = np.array([r.index for r in rejected], dtype=np.int64)
    n_yaw = len(YAW_ALTERNATIVES)
    T = np.concatenate([T_all[idx] @ _rz(y) for y in YAW_ALTERNATIVES])
    q, f, _ = collision_free_sets(T, checker, robot=robot)
    ok = f.any(axis=1).reshape(n_yaw, idx.size)
    chosen: dict[int, int] = {}
    still = []
    for col, (i, rej) in enumerate(zip(idx.tolist(), rejected, strict=True)):
        prev = chosen.get(i - 1)
        if prev is not None and ok[prev, col]:
            y = prev
        elif ok[:, col].any():
            y = int(np.argmax(ok[:, col]))
        else:
            still.append(rej)
            continue
        chosen[i] = y
        row = y * idx.size + col
        T_all[i], q_sets[i], free[i] = T[row], q[row], f[row]
    return still


class _ChainPlanner:
    """The chains-and-transfers search over the kept waypoints (see the module docstring)."""

    def __init__(
        self,
        *,
        T: F64,
        qs: F64,
        fs: NDArray[np.bool_],
        steps: _Steps,
        checker: CollisionChecker,
        L: float,
        standoff_m: float,
        contact_res: float,
        free_res: float,
        rrt_time_s: float,
        rrt_budget_s: float,
        seed: int,
        robot: RobotDescription,
        speed_scale: float,
    ) -> None:
        self.T, self.qs, self.fs, self.steps = T, qs, fs, steps
        self.checker, self.L, self.robot = checker, L, robot
        self.standoff_m, self.contact_res, self.free_res = standoff_m, contact_res, free_res
        self.rrt_time_s, self.rrt_left_s, self.seed = rrt_time_s, rrt_budget_s, seed
        self.speed_scale = speed_scale
        K = T.shape[0]
        self.table = StepTable.build(qs, fs)
        self.path = np.full((K, 6), np.nan)
        self.dropped = np.zeros(K, dtype=bool)
        self.drop_detail: dict[int, str] = {}
        self.chains: list[Chain] = []
        self.transfers: list[Transfer] = []
        self.candidates: list[StartCandidate] = []
        self.chosen = 0
        self.stats: dict[str, float] = {
            "rrt_calls": 0,
            "transfer_checks": 0,
            "contact_steps": 0,
            "contact_states_checked": 0,
            "backtracked": 0,
        }
        self._lifts: dict[tuple[int, float, bytes], F64 | None] = {}
        self._excluded: dict[int, set[int]] = {}

    # -- transfers ------------------------------------------------------------------
    def _lift(self, k: int, q: F64, factor: float) -> F64 | None:
        """The free lift at waypoint k from configuration q (cached), or None."""
        key = (k, factor, np.round(q, 9).tobytes())
        if key not in self._lifts:
            self._lifts[key] = free_lift(
                self.checker,
                self.T[k],
                q,
                self.standoff_m * factor,
                resolution_rad=self.free_res,
                robot=self.robot,
            )
        return self._lifts[key]

    def _can_lift(self, k: int) -> bool:
        return any(self._lift(k, self.path[k], f) is not None for f in STANDOFF_FACTORS)

    def _transfer(self, a: int, qa: F64, b: int, qb: F64, kind: TransferKind) -> Transfer | None:
        """A checked transfer from waypoint a to b (each factor of the standoff in turn)."""
        for f in STANDOFF_FACTORS:
            up_a = self._lift(a, qa, f)
            if up_a is None:
                continue
            up_b = self._lift(b, qb, f)
            if up_b is None:
                continue
            t = time.perf_counter()
            tr = connect_lifts(
                self.checker,
                up_a,
                up_b,
                before=b,
                kind=kind,
                standoff_m=self.standoff_m * f,
                resolution_rad=self.free_res,
                rrt_time_s=min(self.rrt_time_s, max(self.rrt_left_s, 0.0)),
                seed=self.seed + b,
                robot=self.robot,
                speed_scale=self.speed_scale,
            )
            dt = time.perf_counter() - t
            self.stats["transfer_checks"] += 1
            if dt > 0.05:  # only RRT-Connect takes this long
                self.rrt_left_s -= dt
            if tr is not None:
                self.stats["rrt_calls"] += int(tr.used_rrt)
                return tr
        return None

    def _back_up(self, last: int) -> int:
        """The last waypoint of the current chain where the arm can lift off, looking back
        at most :data:`BACKTRACK` waypoints (not before the chain's first or past a
        transfer); the waypoints after it are un-planned. −1 when there is none."""
        chain = self.chains[-1]
        floor = max(chain.first, last - BACKTRACK)
        floor = max([floor, *(t.before for t in self.transfers if t.before <= last)])
        k = last
        while k >= floor and not self._can_lift(k):
            k -= 1
        if k < floor:
            return -1
        if k < last:
            # the next chain must leave on another branch: this one leads into the dead end
            for j in range(k + 1, last + 1):
                b = branch_of(self.path[j][None], self.qs[j])[0]
                self._excluded[j] = {int(b)} if b >= 0 else set()
            self.path[k + 1 : last + 1] = np.nan
            steps = np.linalg.norm(np.diff(self.path[chain.first : k + 1], axis=0), axis=1)
            self.chains[-1] = Chain(
                chain.first, k + 1 - chain.first, chain.branch, chain.gen_count, float(steps.sum())
            )
            self.stats["backtracked"] += last - k
        return k

    # -- checking a chain ------------------------------------------------------------
    def _contact_steps_free(self, first: int, chain: F64) -> NDArray[np.bool_]:
        """(n,) for each step into chain position j ≥ 1 made in contact: its joint line is
        free (the patch moving with the tcp); True for the other steps.

        A step is cut into ⌈D / margin⌉ equal parts, D the bound on how far any robot
        point moves along it (:func:`~backend.planning.motion.step_displacement`), and the
        states between the parts are checked: both ends of every part are then clear by
        the margin and no point of a part is farther than half the margin from an end.
        """
        n = chain.shape[0]
        ok = np.ones(n, dtype=bool)
        if n < 2:
            return ok
        pos = first + np.arange(1, n)
        contact = self.steps.contact[pos]
        D = step_displacement(self.checker, chain)
        parts = np.maximum(np.ceil(D / self.checker.margin_m).astype(np.int64), 1)
        need = np.nonzero(contact & (parts > 1))[0]
        self.stats["contact_steps"] += int(contact.sum())
        self.stats["contact_states_checked"] += int((parts[need] - 1).sum())
        if need.size == 0:
            return ok
        P = self.T[:, :3, 3]
        k = parts[need]
        owner = np.repeat(need, k - 1)
        frac = (np.arange(owner.size) - np.repeat(np.cumsum(k - 1) - (k - 1), k - 1) + 1) / (
            np.repeat(k, k - 1)
        )
        qa, qb = chain[owner], chain[owner + 1]
        states = qa + frac[:, None] * (qb - qa)
        pa, pb = P[first + owner], P[first + owner + 1]
        patch = pa + frac[:, None] * (pb - pa)
        hit = ~self.checker.free(states, patch_centers=patch)
        ok[np.unique(owner[hit]) + 1] = False
        return ok

    def _verify(self, first: int, chain: F64) -> tuple[int, list[Transfer]]:
        """How many waypoints of a greedy chain hold, and the line transfers inside them."""
        n = chain.shape[0]
        slide_ok = self._contact_steps_free(first, chain)
        out: list[Transfer] = []
        for j in range(1, n):
            k = first + j
            if self.steps.contact[k] and slide_ok[j]:
                continue
            # a lift between segments, or a blocked in-contact step: transfer in the air
            tr = self._transfer(k - 1, chain[j - 1], k, chain[j], "line")
            if tr is None:
                return j, out
            out.append(tr)
        return n, out

    # -- the search ------------------------------------------------------------------
    def _chains_from(
        self, pos: int, ref: F64 | None, canonical: bool
    ) -> tuple[F64, NDArray[np.int64], NDArray[np.int64], F64, F64]:
        fs0 = self.fs[pos].copy()
        for b in self._excluded.get(pos, ()):
            fs0[b] = False
        if not fs0.any():
            z = np.zeros((0, 6))
            e = np.zeros(0, np.int64)
            return z, e, e, np.zeros(0), np.zeros((0, self.T.shape[0] - pos, 6))
        starts, branches = _starts(self.qs[pos], fs0, ref, self.robot, canonical=canonical)
        held = self.steps.contact[pos:].copy()
        held[0] = True
        tab = StepTable(self.table.next[pos:], self.table.delta[pos:], self.table.length[pos:])
        gen, cost, paths = greedy_chains(
            self.qs[pos:], self.fs[pos:], starts, self.L, held=held, robot=self.robot, table=tab
        )
        return starts, branches, gen, cost, paths

    def run(
        self,
        strategy: str,
        q_current: F64 | None,
        accept_start: Callable[[F64, F64], bool] | None,
    ) -> None:
        K = self.T.shape[0]
        pos = 0
        last = -1  # position of the last planned waypoint
        skipped = 0  # first waypoints left out because no approach reaches them
        t_start = time.perf_counter()
        while pos < K:
            first_chain = last < 0
            ref = q_current if first_chain else self.path[last]
            starts, branches, gen, cost, paths = self._chains_from(pos, ref, first_chain)
            if starts.shape[0] == 0:
                self.dropped[pos] = True
                self.drop_detail[pos] = (
                    "reachable only on an IK branch that leads into a dead end (the arm "
                    "cannot lift off before that chain breaks)"
                )
                pos += 1
                continue
            cands = [
                StartCandidate(starts[k], int(branches[k]), int(gen[k]), float(cost[k]))
                for k in range(starts.shape[0])
            ]
            if first_chain:
                order = start_order(cands, strategy, q_current)
                chosen = None
                for c in order:
                    if accept_start is None or accept_start(starts[c], self.T[pos]):
                        chosen = int(c)
                        break
                    if time.perf_counter() - t_start > START_BUDGET_S:
                        break
                if (
                    chosen is None
                    and pos + 1 < K
                    and time.perf_counter() - t_start < START_BUDGET_S
                    and skipped < max(START_SKIP, K // 2)
                ):
                    # no approach reaches this waypoint: start the scan at a later one
                    skipped += 1
                    self.dropped[pos] = True
                    self.drop_detail[pos] = (
                        "no approach from the capture configuration reaches any of its "
                        "configurations (the scan starts at a later waypoint)"
                    )
                    pos += 1
                    continue
                if chosen is None:
                    chosen = int(order[0])  # no approach: the plan says so, the scan refuses it
                self.candidates, self.chosen = cands, chosen
            else:
                src = last if self._can_lift(last) else self._back_up(last)
                if src < 0:
                    # the arm cannot leave the chain: nothing after it is reachable from here
                    for k in range(pos, K):
                        self.dropped[k] = True
                        self.drop_detail[k] = (
                            f"the arm cannot lift off near kept waypoint {last} to reach it"
                        )
                    break
                if src != last:
                    last, pos = src, src + 1
                    continue  # plan the next chain from the waypoint after src
                order = start_order(cands, "longest", ref)
                chosen = None
                for c in order[:4]:
                    tr = self._transfer(last, self.path[last], pos, starts[c], "reconfiguration")
                    if tr is not None:
                        self.transfers.append(tr)
                        chosen = int(c)
                        break
                if chosen is None:
                    self.dropped[pos] = True
                    self.drop_detail[pos] = (
                        "no collision-free transfer from the previous waypoint reaches any "
                        "of its configurations"
                    )
                    pos += 1
                    continue
            n = int(gen[chosen])
            chain = paths[chosen, :n]
            n_ok, line_transfers = self._verify(pos, chain)
            self.path[pos : pos + n_ok] = chain[:n_ok]
            self.transfers.extend(line_transfers)
            steps = np.linalg.norm(np.diff(chain[:n_ok], axis=0), axis=1)
            self.chains.append(Chain(pos, n_ok, int(branches[chosen]), n, float(steps.sum())))
            last = pos + n_ok - 1
            pos += n_ok
