"""Joint-space motions: checked interpolation, line-or-RRT connection, time parameterisation.

Every motion a plan contains (approach, transfers, the in-contact steps between waypoints)
is a joint-space polyline. It is checked state by state at a resolution of
``resolution_rad`` (the largest change of any joint between neighbouring states), so the
executor that moves along the same lines moves through checked states only.

``connect`` joins two configurations: the straight joint line when it is free, otherwise
OMPL's RRT-Connect (SPEC §5.5) with this checker as its validity test and a batched
motion validator (one vectorised check per tree edge instead of one call per state),
sampling in a box around the two ends, then random shortcuts. ``time_parameterize`` gives
a synchronised trapezoid per segment (rest at every vertex) within a fraction of the
joint speed and acceleration limits; ``sample_trajectory`` evaluates it, which is what
the executor streams.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from backend.core.arrays import F64
from backend.robot import UR10E, RobotDescription

from .collision import CollisionChecker

SPEED_SCALE = 0.5
"""Fraction of the joint speed and acceleration limits planned motions use."""


def interpolate(q0: ArrayLike, q1: ArrayLike, resolution_rad: float) -> F64:
    """States (n, 6) on the line q0 → q1, ends included, no joint moving more than the
    resolution between neighbours."""
    a, b = np.asarray(q0, dtype=np.float64), np.asarray(q1, dtype=np.float64)
    n = max(int(np.ceil(np.max(np.abs(b - a)) / resolution_rad)), 1) + 1
    t = np.linspace(0.0, 1.0, n)[:, None]
    return np.asarray(a + t * (b - a))


def densify(path: ArrayLike, resolution_rad: float) -> tuple[F64, NDArray[np.int64], F64]:
    """States along a polyline (K, 6) at the resolution, all segments at once.

    Returns:
        States (S, 6) (every vertex included once, in order), the segment index (S,) of
        each state (the segment it ends; 0 for the first vertex) and its fraction (S,)
        along that segment.
    """
    P = np.asarray(path, dtype=np.float64).reshape(-1, 6)
    if P.shape[0] < 2:
        return P.copy(), np.zeros(P.shape[0], np.int64), np.ones(P.shape[0])
    d = np.diff(P, axis=0)
    n = np.maximum(np.ceil(np.max(np.abs(d), axis=1) / resolution_rad).astype(np.int64), 1)
    seg = np.repeat(np.arange(n.size), n)
    start = np.r_[0, np.cumsum(n)[:-1]]
    k = np.arange(seg.size) - start[seg] + 1
    frac = k / n[seg]
    states = P[seg] + frac[:, None] * d[seg]
    return (
        np.concatenate([P[:1], states]),
        np.r_[0, seg].astype(np.int64),
        np.r_[0.0, frac],
    )


def path_free(
    checker: CollisionChecker, path: ArrayLike, resolution_rad: float, **kwargs: object
) -> bool:
    """True when every state along the polyline (K, 6) is free at the resolution."""
    states, _, _ = densify(path, resolution_rad)
    return bool(np.all(checker.free(states, **kwargs)))


@dataclass(frozen=True)
class Connection:
    """A collision-free joint-space polyline between two configurations.

    Attributes:
        path: (K, 6) vertices [rad], the two ends included.
        used_rrt: True when the straight line was blocked and RRT-Connect planned.
        resolution_rad: Largest joint step between checked states [rad].
    """

    path: F64
    used_rrt: bool
    resolution_rad: float


def _box(a: F64, b: F64, pad_rad: float, robot: RobotDescription) -> tuple[F64, F64]:
    lo = np.maximum(np.minimum(a, b) - pad_rad, robot.q_min)
    hi = np.minimum(np.maximum(a, b) + pad_rad, robot.q_max)
    return lo, hi


def rrt_connect(
    checker: CollisionChecker,
    q_from: F64,
    q_to: F64,
    *,
    resolution_rad: float,
    time_limit_s: float,
    seed: int,
    robot: RobotDescription = UR10E,
    pad_rad: float = 1.5,
    range_rad: float = 0.6,
    free: Callable[[F64], NDArray[np.bool_]] | None = None,
) -> F64 | None:
    """OMPL RRT-Connect in joint space; None when no path is found in time.

    States are sampled in the box spanned by the two ends, widened by ``pad_rad`` on
    every joint and cut to the joint ranges; a tree edge is accepted when all its states
    at ``resolution_rad`` are free (one batched check per edge).

    Args:
        checker: The collision checker.
        q_from: (6,) start [rad].
        q_to: (6,) goal [rad].
        resolution_rad: Check resolution along edges [rad].
        time_limit_s: Planning time budget [s].
        seed: OMPL's random seed.
        robot: Joint ranges.
        pad_rad: Widening of the sampling box [rad].
        range_rad: Longest tree edge (Euclidean in joint space) [rad].
        free: ``(S, 6) → (S,)`` validity of states (default: ``checker.free``).
    """
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    is_free = free if free is not None else checker.free
    ou.setLogLevel(ou.LOG_NONE)
    ou.RNG.setSeed(int(seed) + 1)
    space = ob.RealVectorStateSpace(6)
    lo, hi = _box(q_from, q_to, pad_rad, robot)
    bounds = ob.RealVectorBounds(6)
    for j in range(6):
        bounds.setLow(j, float(lo[j]))
        bounds.setHigh(j, float(hi[j]))
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)

    def as_array(state: object) -> F64:
        return np.array([state[j] for j in range(6)])  # type: ignore[index]

    def valid(state: object) -> bool:
        return bool(is_free(as_array(state)[None])[0])

    class BatchedMotion(ob.MotionValidator):  # type: ignore[misc]  # OMPL has no stubs
        """A tree edge is valid when every state on it at the resolution is free."""

        def checkMotion(self, s1: object, s2: object, *args: object) -> bool:
            states = interpolate(as_array(s1), as_array(s2), resolution_rad)
            return bool(np.all(is_free(states[1:])))

    si.setStateValidityChecker(valid)
    motion = BatchedMotion(si)
    si.setMotionValidator(motion)
    si.setup()
    ss = og.SimpleSetup(si)
    start, goal = space.allocState(), space.allocState()
    for j in range(6):
        start[j], goal[j] = float(q_from[j]), float(q_to[j])
    ss.setStartAndGoalStates(start, goal)
    planner = og.RRTConnect(si)
    planner.setRange(range_rad)
    ss.setPlanner(planner)
    solved = ss.solve(time_limit_s)
    if not solved or not ss.haveExactSolutionPath():
        return None
    p = ss.getSolutionPath()
    return np.array([as_array(p.getState(i)) for i in range(p.getStateCount())])


def shortcut(
    checker: CollisionChecker,
    path: F64,
    resolution_rad: float,
    rng: np.random.Generator,
    *,
    iterations: int = 60,
    free: Callable[[F64], NDArray[np.bool_]] | None = None,
) -> F64:
    """Shorten a path by replacing random sub-paths with checked straight lines."""
    is_free = free if free is not None else checker.free
    P = [np.asarray(p, dtype=np.float64) for p in path]
    for _ in range(iterations):
        if len(P) < 3:
            break
        i, j = sorted(rng.choice(len(P), size=2, replace=False))
        if j - i < 2:
            continue
        if np.all(is_free(interpolate(P[i], P[j], resolution_rad))):
            P = P[: i + 1] + P[j:]
    return np.stack(P)


def connect(
    checker: CollisionChecker,
    q_from: ArrayLike,
    q_to: ArrayLike,
    *,
    resolution_rad: float = 0.005,
    rrt_time_s: float = 1.0,
    seed: int = 0,
    robot: RobotDescription = UR10E,
    free: Callable[[F64], NDArray[np.bool_]] | None = None,
) -> Connection | None:
    """A collision-free polyline q_from → q_to: the joint line, else RRT-Connect.

    The ends themselves are not tested (the caller knows why they are free). Returns
    None when RRT-Connect finds nothing within ``rrt_time_s``.
    """
    a = np.asarray(q_from, dtype=np.float64)
    b = np.asarray(q_to, dtype=np.float64)
    is_free = free if free is not None else checker.free
    line = interpolate(a, b, resolution_rad)
    if np.all(is_free(line[1:-1])) if line.shape[0] > 2 else True:
        return Connection(np.stack([a, b]), False, resolution_rad)
    if rrt_time_s <= 0:
        return None
    found = rrt_connect(
        checker,
        a,
        b,
        resolution_rad=resolution_rad,
        time_limit_s=rrt_time_s,
        seed=seed,
        robot=robot,
        free=is_free,
    )
    if found is None:
        return None
    found[0], found[-1] = a, b
    rng = np.random.default_rng(seed)
    path = shortcut(checker, found, resolution_rad, rng, free=is_free)
    return Connection(path, True, resolution_rad)


def trapezoid_duration(dq: F64, v_max: F64, a_max: F64) -> float:
    """Time [s] of a rest-to-rest move dq (6,) with every joint under its limits.

    Each joint's fastest trapezoid (triangle if it cannot reach v_max) is computed;
    the slowest joint sets the segment time and the others are scaled to it.
    """
    d = np.abs(dq)
    tri = d < v_max**2 / a_max
    t = np.where(tri, 2.0 * np.sqrt(d / a_max), d / v_max + v_max / a_max)
    return float(t.max())


def _fraction(dq: F64, D: float, v: F64, a: F64) -> float | None:
    """Acceleration-phase fraction f of a synchronised trapezoid of duration D [s] that
    keeps every joint within v and a; None if no f does.

    With progress s(τ) accelerating for f·D, cruising and decelerating for f·D, joint j
    peaks at |dq_j| / ((1 − f) D) and accelerates at |dq_j| / (f (1 − f) D²).
    """
    d = np.abs(dq)
    c = float(np.max(d / (a * D * D)))
    if c > 0.25:
        return None
    f_lo = 0.5 * (1.0 - np.sqrt(1.0 - 4.0 * c))
    f_hi = min(1.0 - float(np.max(d / (v * D))), 0.5)
    return float(f_lo) if f_lo <= f_hi + 1e-12 else None


def time_parameterize(
    path: F64, robot: RobotDescription = UR10E, *, scale: float = SPEED_SCALE
) -> F64:
    """Arrival times (K,) [s] at the vertices of a path (K, 6), rest at each vertex.

    Each segment's duration is the smallest for which one synchronised trapezoid keeps
    every joint within the scaled limits (found in closed form per joint bound, then
    confirmed; a 0.1 % stretch covers rounding).

    Args:
        path: Joint path [rad].
        robot: Supplies ``v_max`` [rad/s] and ``a_max`` [rad/s²].
        scale: Fraction of the limits to use (0, 1].
    """
    v, a = robot.v_max * scale, robot.a_max * scale
    dts = []
    for i in range(path.shape[0] - 1):
        dq = path[i + 1] - path[i]
        if not np.any(dq):
            dts.append(0.0)
            continue
        D = max(trapezoid_duration(dq, v, a), 1e-9)
        while _fraction(dq, D, v, a) is None:
            D *= 1.001
        dts.append(D)
    return np.asarray(np.r_[0.0, np.cumsum(dts)])


def sample_trajectory(
    path: F64,
    times: F64,
    t: ArrayLike,
    robot: RobotDescription = UR10E,
    *,
    scale: float = SPEED_SCALE,
) -> F64:
    """Configurations (T, 6) at times t of the synchronised trapezoidal profile.

    All joints of a segment share one progress profile s(τ), so the motion stays on the
    joint-space line; its acceleration fraction is the one :func:`time_parameterize`
    found feasible for the segment (same ``scale``).
    """
    v, a = robot.v_max * scale, robot.a_max * scale
    tt = np.clip(np.asarray(t, dtype=np.float64).reshape(-1), 0.0, times[-1])
    if path.shape[0] == 1:
        return np.repeat(path, tt.size, axis=0)
    k = np.clip(np.searchsorted(times, tt, side="right") - 1, 0, len(times) - 2)
    out = np.empty((tt.size, 6))
    for seg in np.unique(k):
        sel = k == seg
        D = times[seg + 1] - times[seg]
        dq = path[seg + 1] - path[seg]
        if D <= 0:
            out[sel] = path[seg + 1]
            continue
        f = _fraction(dq, D, v, a) or 0.5
        tau = (tt[sel] - times[seg]) / D
        vp = 1.0 / (1.0 - f)
        s_ = np.where(
            tau < f,
            0.5 * vp / f * tau**2,
            np.where(tau <= 1 - f, vp * (tau - 0.5 * f), 1.0 - 0.5 * vp / f * (1 - tau) ** 2),
        )
        out[sel] = path[seg] + s_[:, None] * dq
    return out


def step_displacement(checker: CollisionChecker, path: ArrayLike) -> F64:
    """(K − 1,) an upper bound [m] of how far any point of the robot and tool moves on
    each joint-space step of a path (K, 6).

    For every collision body, its bounding sphere's centre moves by |Δc| and the body
    turns by the angle θ of its frame's relative rotation, so no point of it moves more
    than |Δc| + θ·ρ (ρ the bounding radius) between the two ends; along the joint line in
    between a point's path deviates from that chord by a second-order term, covered by a
    10 % allowance. A step whose bound D is at most the checker's margin needs no states
    in between: both ends are clear by the margin, and no point of the interior is
    farther than D/2 from one of them.
    """
    from .geometry import frames_fast

    P = np.asarray(path, dtype=np.float64).reshape(-1, 6)
    if P.shape[0] < 2:
        return np.zeros(0)
    m = checker.model
    F = frames_fast(P, checker.robot)  # (8, K, 3, 4)
    frames = np.array([p.frame for p in m.primitives])
    R = F[frames, :, :, :3]  # (B, K, 3, 3)
    t = F[frames, :, :, 3]
    c = np.einsum("bkij,bj->bki", R, m.bound_center) + t  # (B, K, 3)
    dc = np.linalg.norm(np.diff(c, axis=1), axis=2)  # (B, K-1)
    tr = np.einsum("bkij,bkij->bk", R[:, :-1], R[:, 1:])
    theta = np.arccos(np.clip(0.5 * (tr - 1.0), -1.0, 1.0))
    D = dc + theta * m.bound_radius[:, None]
    return np.asarray(1.1 * D.max(axis=0))
