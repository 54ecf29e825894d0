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

This module owns the free sets Ω_p (:func:`collision_free_sets`, with the turned yaws),
the result (:class:`CSpacePlan`, :class:`Rejection`) and the entry point
:func:`preplan`; the chains are :mod:`backend.planning.chains`, the search over them
:mod:`backend.planning.chain_planner`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from backend.core.arrays import F64
from backend.core.transforms import invert_T
from backend.robot import UR10E, RobotDescription, ik_flange

from .chain_planner import Chain, _ChainPlanner, _classify
from .chains import STRATEGIES, StartCandidate
from .collision import CollisionChecker
from .errors import NoPlanError, PlanInputError
from .motion import SPEED_SCALE
from .transfers import Transfer

YAW_ALTERNATIVES: tuple[float, ...] = (np.pi, 0.5 * np.pi, -0.5 * np.pi)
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
    """(4, 4) rotation by ``a`` [rad] about z."""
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
