"""Approach from the current configuration to the scan's start (SPEC §5.5).

A straight joint-space line checked at a fine resolution; if it is blocked, OMPL's
RRT-Connect with the same collision checker, then shortcutting (random pairs of path
states joined by checked straight lines) and a time parameterisation within the joint
speed and acceleration limits (a synchronised trapezoidal profile per segment, at rest
at every path vertex).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from backend.robot import UR10E, RobotDescription

from .collision import CollisionChecker
from .errors import NoPlanError

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class Approach:
    """A collision-free joint path with timing.

    Attributes:
        path: (K, 6) path vertices from the current to the start configuration [rad].
        times: (K,) arrival time at each vertex [s] (at rest there).
        used_rrt: True when the straight line was blocked and RRT-Connect planned.
        checked_resolution_rad: Largest joint step between checked states [rad].
    """

    path: F64
    times: F64
    used_rrt: bool
    checked_resolution_rad: float

    @property
    def duration_s(self) -> float:
        return float(self.times[-1])

    @property
    def length_rad(self) -> float:
        return float(np.linalg.norm(np.diff(self.path, axis=0), axis=1).sum())


def interpolate(q0: ArrayLike, q1: ArrayLike, resolution_rad: float) -> F64:
    """States (n, 6) on the line q0 → q1, ends included, no joint moving more than the
    resolution between neighbours."""
    a, b = np.asarray(q0, dtype=np.float64), np.asarray(q1, dtype=np.float64)
    n = max(int(np.ceil(np.max(np.abs(b - a)) / resolution_rad)), 1) + 1
    t = np.linspace(0.0, 1.0, n)[:, None]
    return np.asarray(a + t * (b - a))


def path_free(
    checker: CollisionChecker, path: ArrayLike, resolution_rad: float, **kwargs: object
) -> bool:
    """True when every state along the polyline (K, 6) is free at the resolution."""
    P = np.asarray(path, dtype=np.float64)
    states = np.concatenate(
        [interpolate(P[i], P[i + 1], resolution_rad) for i in range(P.shape[0] - 1)]
    )
    return bool(np.all(checker.free(states, **kwargs)))


def shortcut(
    checker: CollisionChecker,
    path: F64,
    resolution_rad: float,
    rng: np.random.Generator,
    *,
    iterations: int = 100,
) -> F64:
    """Shorten a path by replacing random sub-paths with checked straight lines."""
    P = [np.asarray(p, dtype=np.float64) for p in path]
    for _ in range(iterations):
        if len(P) < 3:
            break
        i, j = sorted(rng.choice(len(P), size=2, replace=False))
        if j - i < 2:
            continue
        if path_free(checker, np.stack([P[i], P[j]]), resolution_rad):
            P = P[: i + 1] + P[j:]
    return np.stack(P)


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


def time_parameterize(path: F64, robot: RobotDescription = UR10E, *, scale: float = 1.0) -> F64:
    """Arrival times (K,) [s] at the vertices of a path (K, 6), rest at each vertex.

    Each segment starts from the slowest joint's own fastest trapezoid and is stretched
    (1 % at a time) until one synchronised profile keeps every joint within limits.

    Args:
        path: Joint path [rad].
        robot: Supplies ``v_max`` [rad/s] and ``a_max`` [rad/s²].
        scale: Fraction of the limits to use (0, 1].
    """
    v, a = robot.v_max * scale, robot.a_max * scale
    dts = []
    for i in range(path.shape[0] - 1):
        dq = path[i + 1] - path[i]
        D = max(trapezoid_duration(dq, v, a), 1e-9)
        while np.any(dq) and _fraction(dq, D, v, a) is None:
            D *= 1.01
        dts.append(D if np.any(dq) else 0.0)
    return np.r_[0.0, np.cumsum(dts)]


def sample_trajectory(
    path: F64, times: F64, t: ArrayLike, robot: RobotDescription = UR10E, *, scale: float = 1.0
) -> F64:
    """Configurations (T, 6) at times t of the synchronised trapezoidal profile.

    All joints of a segment share one progress profile s(τ), so the motion stays on the
    joint-space line; its acceleration fraction is the one :func:`time_parameterize`
    found feasible for the segment.
    """
    v, a = robot.v_max * scale, robot.a_max * scale
    tt = np.clip(np.asarray(t, dtype=np.float64), 0.0, times[-1])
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


def rrt_connect(
    checker: CollisionChecker,
    q_from: F64,
    q_to: F64,
    *,
    resolution_rad: float,
    time_limit_s: float,
    seed: int,
    robot: RobotDescription = UR10E,
) -> F64 | None:
    """OMPL RRT-Connect in joint space with the checker as validity test; None on failure."""
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    ou.setLogLevel(ou.LOG_WARN)
    ou.RNG.setSeed(int(seed) + 1)
    space = ob.RealVectorStateSpace(6)
    bounds = ob.RealVectorBounds(6)
    for j in range(6):
        bounds.setLow(j, float(robot.q_min[j]))
        bounds.setHigh(j, float(robot.q_max[j]))
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)

    def valid(state: object) -> bool:
        q = np.array([state[j] for j in range(6)])  # type: ignore[index]
        return bool(checker.free(q[None])[0])

    ss.setStateValidityChecker(valid)
    si = ss.getSpaceInformation()
    # OMPL's motion check step is a fraction of the space extent (Euclidean).
    si.setStateValidityCheckingResolution(resolution_rad / space.getMaximumExtent())
    start, goal = space.allocState(), space.allocState()
    for j in range(6):
        start[j], goal[j] = float(q_from[j]), float(q_to[j])
    ss.setStartAndGoalStates(start, goal)
    ss.setPlanner(og.RRTConnect(si))
    solved = ss.solve(time_limit_s)
    if not solved or not ss.haveExactSolutionPath():
        return None
    p = ss.getSolutionPath()
    return np.array([[p.getState(i)[j] for j in range(6)] for i in range(p.getStateCount())])


def plan_approach(
    checker: CollisionChecker,
    q_from: ArrayLike,
    q_to: ArrayLike,
    *,
    resolution_rad: float = 0.005,
    rrt_time_s: float = 5.0,
    shortcut_iterations: int = 100,
    seed: int = 0,
    robot: RobotDescription = UR10E,
) -> Approach:
    """Collision-free joint path q_from → q_to (both (6,) [rad]) with timing.

    Raises:
        NoPlanError: if an end is in collision or RRT-Connect finds no path in time.
    """
    a = np.asarray(q_from, dtype=np.float64)
    b = np.asarray(q_to, dtype=np.float64)
    ends = checker.check(np.stack([a, b]))
    names = checker.body_names
    for k, label in enumerate(("current", "start")):
        if ends.collides[k]:
            raise NoPlanError(
                f"the {label} configuration is in collision ({names[int(ends.body[k])]}); "
                "no approach exists"
            )
    used_rrt = False
    if path_free(checker, np.stack([a, b]), resolution_rad):
        path = np.stack([a, b])
    else:
        used_rrt = True
        found = rrt_connect(
            checker,
            a,
            b,
            resolution_rad=resolution_rad,
            time_limit_s=rrt_time_s,
            seed=seed,
            robot=robot,
        )
        if found is None:
            raise NoPlanError(f"RRT-Connect found no collision-free approach in {rrt_time_s} s")
        rng = np.random.default_rng(seed)
        path = shortcut(checker, found, resolution_rad, rng, iterations=shortcut_iterations)
        if not path_free(checker, path, resolution_rad):
            # OMPL checks its own interpolation; confirm on ours before trusting it.
            if not path_free(checker, found, resolution_rad):
                raise NoPlanError("the RRT-Connect path failed the fine-resolution check")
            path = found
    return Approach(path, time_parameterize(path, robot), used_rrt, resolution_rad)
