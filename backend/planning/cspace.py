"""Configuration-space pre-planning (thesis ch. 4.2.1, Alg. 3; SPEC §5.4).

For each waypoint pose p every analytic IK branch θ_p^i is found and kept when it is
collision-free: Ω_p. Waypoints with an empty Ω_p are rejected (``unreachable`` when no
branch exists, ``collision`` when all collide) and removed. From every start
configuration k ∈ Ω_0 (the 8 branches and all their ±2π wraps) the chain steps greedily
to the nearest configuration of Ω_{p+1} (NextBestConfig, the wrap of every joint chosen
independently); a step longer than the threshold L breaks the chain there.
GenCount(k) counts the waypoints reached and Cost(k) sums the joint-space steps. The
start is chosen by the operator's strategy; waypoints after the chosen chain's break
are rejected with reason ``joint_jump``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from backend.core.transforms import invert_T
from backend.robot import UR10E, RobotDescription, ik_flange, nearest_solution

from .collision import CollisionChecker
from .errors import NoPlanError, PlanInputError

F64 = NDArray[np.float64]
Strategy = Literal["closest", "longest", "shortest"]
STRATEGIES: tuple[str, ...] = ("closest", "longest", "shortest")


@dataclass(frozen=True)
class Rejection:
    """A waypoint left out of the plan.

    Attributes:
        index: Waypoint index in the raster path.
        reason: ``unreachable``, ``collision`` or ``joint_jump``.
        detail: Human-readable cause (colliding bodies, the jump size).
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
        gen_count: Waypoints its chain reaches (the start included).
        cost: Summed joint-space step length of the chain [rad].
    """

    q: F64
    branch: int
    gen_count: int
    cost: float


@dataclass(frozen=True)
class CSpacePlan:
    """Result of the pre-planning.

    Attributes:
        waypoint_index: (K,) raster waypoints in the plan, in order.
        joint_path: (K, 6) configuration at each of them [rad].
        candidates: Every start and its chain's GenCount and Cost.
        chosen: Index of the chosen start in ``candidates``.
        strategy: The start strategy used.
        rejected: Waypoints left out, with the reason.
        n_free: (M,) collision-free IK branches per raster waypoint (|Ω_p|).
    """

    waypoint_index: NDArray[np.int64]
    joint_path: F64
    candidates: tuple[StartCandidate, ...]
    chosen: int
    strategy: str
    rejected: tuple[Rejection, ...]
    n_free: NDArray[np.int64]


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
    mi, bi = np.nonzero(valid)
    arm = checker.check(q[mi, bi], tool_env=False)
    arm_free = np.zeros((M, 8), dtype=bool)
    arm_free[mi, bi] = ~arm.collides
    free = valid & arm_free & ~tool.collides[:, None]
    names = checker.body_names
    arm_body = np.full((M, 8), -1, dtype=np.int64)
    arm_body[mi, bi] = arm.body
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
    """NextBestConfig: for each reference (K, 6) the nearest of the candidates (8, 6).

    Each joint takes the ±2π wrap of the candidate closest to the reference (the
    squared distance is separable), inside the joint limits; a slight pull toward zero
    breaks the tie of a π turn (wrist_3 at a snake turn) so the wrist does not wind up
    against its limit turn after turn. NaN candidates never win.
    """
    two_pi = 2.0 * np.pi
    w = cands[None] - ref[:, None]  # (K, 8, 6)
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
    total = best.sum(axis=2)  # inf where a joint has no wrap in limits or NaN
    total[~np.isfinite(total)] = np.inf
    k = np.argmin(total, axis=1)
    rows = np.arange(ref.shape[0])
    res = out[rows, k]
    res[~np.isfinite(total[rows, k])] = np.nan
    return np.asarray(res)


def greedy_chains(
    q_sets: F64,
    free: NDArray[np.bool_],
    starts: F64,
    jump_threshold: float,
    *,
    new_segment: NDArray[np.bool_] | None = None,
    robot: RobotDescription = UR10E,
) -> tuple[NDArray[np.int64], F64, F64]:
    """Alg. 3 chains from many starts at once.

    Args:
        q_sets: (M, 8, 6) IK branches per waypoint (NaN where absent).
        free: (M, 8) collision-free branches (every waypoint has at least one).
        starts: (K, 6) start configurations at waypoint 0.
        jump_threshold: L, the largest joint-space step (Euclidean) [rad].
        new_segment: (M,) True where waypoint p starts a new raster segment; the step
            into it is a transition between lines (the probe's x axis reverses on a
            snake turn, so the wrist turns by π) and is not held to L.
        robot: Supplies the joint limits for the wraps.

    Returns:
        GenCount (K,), Cost (K,) [rad], and the chains (K, M, 6) (NaN after each
        chain's break).
    """
    M = q_sets.shape[0]
    K = starts.shape[0]
    sets = np.where(free[..., None], q_sets, np.nan)
    cur = starts.copy()
    alive = np.ones(K, dtype=bool)
    gen = np.ones(K, dtype=np.int64)
    cost = np.zeros(K)
    paths = np.full((K, M, 6), np.nan)
    paths[:, 0] = cur
    for p in range(1, M):
        idx = np.nonzero(alive)[0]
        if idx.size == 0:
            break
        nxt = _nearest(sets[p], cur[idx], robot)
        step = np.linalg.norm(nxt - cur[idx], axis=1)
        limit = np.inf if new_segment is not None and new_segment[p] else jump_threshold
        ok = np.isfinite(step) & (step <= limit)
        alive[idx[~ok]] = False
        good = idx[ok]
        cur[good] = nxt[ok]
        gen[good] += 1
        cost[good] += step[ok]
        paths[good, p] = nxt[ok]
    return gen, cost, paths


def choose_start(candidates: list[StartCandidate], strategy: str, q_current: F64 | None) -> int:
    """Index of the start the strategy picks.

    ``closest``: nearest to the current configuration (ties: longer chain).
    ``longest``: the largest GenCount (ties: nearest to the current configuration).
    ``shortest``: the least Cost among the starts with the largest GenCount.
    """
    if strategy not in STRATEGIES:
        raise PlanInputError(
            f"strategy must be one of {', '.join(STRATEGIES)}, got {strategy!r}", field="strategy"
        )
    gen = np.array([c.gen_count for c in candidates])
    cost = np.array([c.cost for c in candidates])
    ref = np.zeros(6) if q_current is None else np.asarray(q_current, dtype=np.float64)
    dist = np.array([np.linalg.norm(c.q - ref) for c in candidates])
    if strategy == "closest":
        return int(np.lexsort((-gen, dist))[0])
    full = gen == gen.max()
    if strategy == "longest":
        return int(np.lexsort((cost, np.where(full, dist, np.inf)))[0])
    return int(np.lexsort((dist, np.where(full, cost, np.inf)))[0])


def preplan(
    T_base_tcp: ArrayLike,
    checker: CollisionChecker,
    *,
    strategy: str = "longest",
    q_current: ArrayLike | None = None,
    jump_threshold: float = 0.5,
    segment: ArrayLike | None = None,
    transition_resolution_rad: float = 0.03,
    lift_gap_m: float = 0.03,
    transfer_standoff_m: float = 0.02,
    robot: RobotDescription = UR10E,
) -> CSpacePlan:
    """Collision-free joint path over the waypoints by Alg. 3.

    Args:
        T_base_tcp: (M, 4, 4) waypoint tool poses in execution order.
        checker: The collision checker of the capture's environment.
        strategy: ``closest``, ``longest`` or ``shortest`` (see :func:`choose_start`).
        q_current: (6,) the robot's configuration now (the capture pose) [rad].
        jump_threshold: L, the largest joint-space step between waypoints [rad].
        segment: (M,) raster segment of each waypoint; steps between segments are
            transitions, not held to L but checked along their joint-space line (the
            contact patch moving with the tcp) at ``transition_resolution_rad``.
        transition_resolution_rad: Check resolution of transitions [rad].
        lift_gap_m: A segment starting farther than this from the previous waypoint is
            reached by a transfer (the executor's ``ScanConfig.lift_gap_m``): lift
            ``transfer_standoff_m`` along the tool axis, move in a straight tcp line to
            the same standoff over the next start, descend. That path is checked instead
            of the joint line.
        transfer_standoff_m: The transfer's standoff (``ScanConfig.standoff_m``) [m].
        robot: Arm description.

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
    q_sets, free, rejected = collision_free_sets(T_base_tcp, checker, robot=robot)
    keep = np.nonzero(free.any(axis=1))[0]
    if keep.size == 0:
        reasons = sorted({r.reason for r in rejected})
        raise NoPlanError(f"no waypoint has a collision-free configuration ({', '.join(reasons)})")
    qs, fs = q_sets[keep], free[keep]
    branches = np.nonzero(fs[0])[0]
    # Starts: each free branch of Ω_0 in its canonical wrap and in the wrap nearest the
    # current configuration (where the robot would actually arrive).
    canon = qs[0, branches]
    if q_current is not None:
        near = np.array(
            [_nearest(b[None], np.asarray(q_current, float)[None], robot)[0] for b in canon]
        )
        starts = np.concatenate([canon, near[np.all(np.isfinite(near), axis=1)]])
        src = np.r_[np.arange(branches.size), np.nonzero(np.all(np.isfinite(near), axis=1))[0]]
    else:
        starts, src = canon, np.arange(branches.size)
    starts, uniq = np.unique(np.round(starts, 12), axis=0, return_index=True)
    src = src[uniq]
    T_all = np.asarray(T_base_tcp, dtype=np.float64).reshape(-1, 4, 4)
    seg = np.zeros(T_all.shape[0], np.int64) if segment is None else np.asarray(segment)
    new_seg = np.r_[False, seg[keep][1:] != seg[keep][:-1]]
    gen, cost, paths = greedy_chains(
        qs, fs, starts, jump_threshold, new_segment=new_seg, robot=robot
    )
    cands = [
        StartCandidate(starts[k], int(branches[src[k]]), int(gen[k]), float(cost[k]))
        for k in range(starts.shape[0])
    ]
    qc = None if q_current is None else np.asarray(q_current, dtype=np.float64)
    chosen = choose_start(cands, strategy, qc)
    n = int(gen[chosen])
    chain = paths[chosen, :n]
    broken = _first_bad_transition(
        checker,
        chain,
        T_all[keep[:n]],
        new_seg[:n],
        transition_resolution_rad,
        lift_gap_m=lift_gap_m,
        standoff_m=transfer_standoff_m,
        robot=robot,
    )
    if broken is not None:
        n = broken
        chain = chain[:n]
        first = int(keep[n])
        rejected.append(
            Rejection(
                first, "collision", "the joint-space transition from the previous line collides"
            )
        )
        rejected.extend(
            Rejection(int(i), "joint_jump", f"after the chain broke at waypoint {first}")
            for i in keep[n + 1 :]
        )
    elif n < keep.size:
        step = np.linalg.norm(
            nearest_solution(np.where(fs[n, :, None], qs[n], np.nan), chain[-1], robot=robot)
            - chain[-1]
        )
        first = int(keep[n])
        rejected.append(
            Rejection(
                first, "joint_jump", f"joint-space step {step:.3f} rad > L = {jump_threshold} rad"
            )
        )
        rejected.extend(
            Rejection(int(i), "joint_jump", f"after the chain broke at waypoint {first}")
            for i in keep[n + 1 :]
        )
    rejected.sort(key=lambda r: r.index)
    return CSpacePlan(
        waypoint_index=keep[:n].astype(np.int64),
        joint_path=chain,
        candidates=tuple(cands),
        chosen=chosen,
        strategy=strategy,
        rejected=tuple(rejected),
        n_free=free.sum(axis=1).astype(np.int64),
    )


def _transfer_states(
    checker: CollisionChecker,
    Ta: F64,
    Tb: F64,
    qa: F64,
    qb: F64,
    standoff_m: float,
    step_m: float,
    robot: RobotDescription,
) -> tuple[F64, F64, bool]:
    """Configurations (K, 6) of a lift–move–descend transfer from pose Ta to Tb (4, 4),
    the patch centre per configuration (NaN far from contact) and whether IK exists."""
    ua, ub = Ta[:3, 2], Tb[:3, 2]
    pa, pb = Ta[:3, 3], Tb[:3, 3]
    up_a, up_b = pa - standoff_m * ua, pb - standoff_m * ub
    k_lift = max(int(np.ceil(standoff_m / step_m)), 1) + 1
    k_move = max(int(np.ceil(np.linalg.norm(up_b - up_a) / step_m)), 1) + 1
    t1 = np.linspace(0.0, 1.0, k_lift)[:, None]
    t2 = np.linspace(0.0, 1.0, k_move)[:, None]
    pos = np.concatenate(
        [pa + t1 * (up_a - pa), up_a + t2 * (up_b - up_a), up_b + t1 * (pb - up_b)]
    )
    # orientation: a's during the lift, b's during the descent, the nearer one in between
    rot = np.concatenate(
        [
            np.broadcast_to(Ta[:3, :3], (k_lift, 3, 3)),
            np.where((t2 < 0.5)[:, :, None], Ta[:3, :3], Tb[:3, :3]),
            np.broadcast_to(Tb[:3, :3], (k_lift, 3, 3)),
        ]
    )
    T = np.broadcast_to(np.eye(4), (pos.shape[0], 4, 4)).copy()
    T[:, :3, :3], T[:, :3, 3] = rot, pos
    ik = ik_flange(T @ invert_T(checker.tool.T_flange_tcp), robot=robot)
    ref = np.concatenate([np.repeat(qa[None], k_lift + k_move // 2, 0)])
    ref = np.concatenate([ref, np.repeat(qb[None], pos.shape[0] - ref.shape[0], 0)])
    q = nearest_solution(ik.q, ref, robot=robot)
    ok = bool(np.all(np.isfinite(q)))
    q[0], q[-1] = qa, qb
    patch = np.full((pos.shape[0], 3), np.nan)
    patch[:k_lift] = pa
    patch[-k_lift:] = pb
    return q, patch, ok


def _first_bad_transition(
    checker: CollisionChecker,
    chain: F64,
    poses: F64,
    new_segment: NDArray[np.bool_],
    resolution_rad: float,
    *,
    lift_gap_m: float = 0.03,
    standoff_m: float = 0.02,
    step_m: float = 0.005,
    robot: RobotDescription = UR10E,
) -> int | None:
    """Index of the first chain step into a new segment whose transition collides.

    Short steps (≤ ``lift_gap_m`` between the tcp positions) are checked along their
    joint-space line with the contact patch moving with the tcp; longer ones along the
    executor's lift–move–descend transfer (patch only on the lift and descent). All
    transitions are checked in one batch.
    """
    steps = np.nonzero(new_segment)[0]
    if steps.size == 0:
        return None
    points = poses[:, :3, 3]
    states, patch, owner = [], [], []
    bad_ik: list[int] = []
    for p in steps:
        a, b = chain[p - 1], chain[p]
        if np.linalg.norm(points[p] - points[p - 1]) > lift_gap_m:
            q, pc, ok = _transfer_states(
                checker, poses[p - 1], poses[p], a, b, standoff_m, step_m, robot
            )
            if not ok:
                bad_ik.append(int(p))
                continue
            # joint steps between samples finer than the resolution
            fine = [q[:1]]
            fine_pc = [pc[:1]]
            for i in range(1, q.shape[0]):
                k = max(int(np.ceil(np.max(np.abs(q[i] - q[i - 1])) / resolution_rad)), 1)
                t = np.linspace(0.0, 1.0, k + 1)[1:, None]
                fine.append(q[i - 1] + t * (q[i] - q[i - 1]))
                fine_pc.append(np.repeat(pc[i][None], k, 0))
            states.append(np.concatenate(fine))
            patch.append(np.concatenate(fine_pc))
        else:
            k = max(int(np.ceil(np.max(np.abs(b - a)) / resolution_rad)), 1) + 1
            t = np.linspace(0.0, 1.0, k)[:, None]
            states.append(a + t * (b - a))
            patch.append(points[p - 1] + t * (points[p] - points[p - 1]))
        owner.append(np.full(states[-1].shape[0], p))
    bad = list(bad_ik)
    if states:
        S, Pc, own = np.concatenate(states), np.concatenate(patch), np.concatenate(owner)
        # far from contact (NaN patch) the patch is moved out of reach
        Pc = np.where(np.isnan(Pc), 1e6, Pc)
        hit = ~checker.free(S, patch_centers=Pc)
        if hit.any():
            bad.append(int(own[hit].min()))
    return min(bad) if bad else None
