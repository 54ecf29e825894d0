"""How the robot gets to a capture configuration: its home at the station, a free joint path.

:func:`home_configuration` is the upright UR pose turned to face the target;
:func:`free_home` finds a collision-free one near it; :func:`joint_path_to` finds a
collision-free joint-space polyline from there to the capture configuration (the joint
line, one or two intermediate configurations, else OMPL's RRT-Connect), every segment
checked by :meth:`sim.configuration_check.ConfigurationCheck.path_free`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from backend.core.arrays import F64

from .configuration_check import ConfigurationCheck


def home_configuration(target_base: F64) -> F64:
    """The default home (6,): the upright, elbow-up UR pose turned to face a point.

    ``[θ1, -π/2, 0, -π/2, 0, 0]`` with θ1 such that the arm's plane faces ``target_base``
    (at θ1 = 0 a UR arm reaches along the base's -x, so θ1 = azimuth + π).
    """
    from backend.robot import wrap_to_pi

    t = np.asarray(target_base, dtype=np.float64)
    th1 = float(wrap_to_pi(np.arctan2(t[1], t[0]) + np.pi))
    return np.array([th1, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0])


def free_home(check: ConfigurationCheck, target_base: F64) -> F64 | None:
    """A collision-free home near :func:`home_configuration`, or None.

    Tries the default, then joint 1 turned by up to ±90° and other upright wrist poses.
    """
    from backend.robot import wrap_to_pi

    base = home_configuration(target_base)
    tries = []
    for wrist in ((-np.pi / 2, 0.0, 0.0), (-np.pi / 2, -np.pi / 2, 0.0), (0.0, -np.pi / 2, 0.0)):
        for turn in np.radians([0, 15, -15, 30, -30, 45, -45, 60, -60, 90, -90]):
            q = base.copy()
            q[0] = wrap_to_pi(base[0] + turn)
            q[3:] = wrist
            tries.append(q)
    Q = np.stack(tries)
    free = check.free_many(Q)
    return Q[int(np.argmax(free))].copy() if free.any() else None


def joint_path_to(
    check: ConfigurationCheck,
    q_start: F64,
    q_goal: F64,
    *,
    seed: int = 0,
    n_candidates: int = 256,
    rrt_time_s: float = 5.0,
) -> F64 | None:
    """A collision-free joint-space polyline (M, 6) from ``q_start`` to ``q_goal``, or None.

    The straight joint line if :meth:`ConfigurationCheck.path_free`; otherwise through one,
    then two intermediate configurations (structured ones — joint 1 turned first or last,
    the arm upright over the goal's wrist — and seeded random ones about the midpoint,
    collision-free and within the joint ranges, shortest path first); otherwise OMPL's
    RRT-Connect, its path cut to the fewest vertices whose segments are free.

    Args:
        check: The exact test (margins kept at every sampled state).
        q_start: Start configuration (6,) [rad], free and within the ranges.
        q_goal: Goal configuration (6,) [rad], free and within the ranges.
        seed: Seed of the random intermediates and of RRT-Connect.
        n_candidates: Random intermediates drawn.
        rrt_time_s: RRT-Connect's time budget [s].
    """
    from backend.robot import UR10E

    a = np.asarray(q_start, dtype=np.float64)
    b = np.asarray(q_goal, dtype=np.float64)
    if check.path_free(np.stack([a, b])):
        return np.stack([a, b])
    rng = np.random.default_rng(seed)
    up = np.array([-np.pi / 2, 0.0])
    structured = [
        np.r_[b[0], a[1:]],
        np.r_[a[0], b[1:]],
        np.r_[b[0], up, b[3:]],
        np.r_[a[0], up, b[3:]],
        np.r_[b[:3], a[3:]],
        np.r_[a[:3], b[3:]],
    ]
    t = rng.uniform(0.2, 0.8, (n_candidates, 1))
    random = a + t * (b - a) + rng.normal(0.0, 0.6, (n_candidates, 6))
    V = np.vstack([np.stack(structured), random])
    lo, hi = UR10E.q_min, UR10E.q_max
    V = V[np.all((V - lo >= 0.0) & (hi - V >= 0.0), axis=1)]
    V = V[check.free_many(V)]
    ends = {-1: a, -2: b}
    cache: dict[tuple[int, int], bool] = {}

    def seg(i: int, j: int) -> bool:  # -1: start, -2: goal, k >= 0: V[k]
        key = (min(i, j), max(i, j))
        if key not in cache:
            cache[key] = check.path_free(np.stack([ends.get(i, V[i]), ends.get(j, V[j])]))
        return cache[key]

    d_a = np.linalg.norm(V - a, axis=1)
    d_b = np.linalg.norm(V - b, axis=1)
    tried = [int(k) for k in np.argsort(d_a + d_b, kind="stable")[:24]]
    for k in tried:
        if seg(-1, k) and seg(k, -2):
            return np.stack([a, V[k], b])
    firsts = [k for k in tried if cache.get((-1, k), False)]
    lasts = [k for k in tried if cache.get((-2, k), False)]
    pairs = sorted(
        (float(d_a[i] + np.linalg.norm(V[i] - V[j]) + d_b[j]), i, j)
        for i in firsts
        for j in lasts
        if i != j
    )
    for _, i, j in pairs[:24]:
        if seg(i, j):
            return np.stack([a, V[i], V[j], b])
    path = _rrt_connect(check, a, b, seed=seed, time_limit_s=rrt_time_s)
    return None if path is None else _fewest_vertices(check, path)


def _rrt_connect(
    check: ConfigurationCheck, a: F64, b: F64, *, seed: int, time_limit_s: float
) -> F64 | None:
    """OMPL RRT-Connect in the joint ranges; an edge is valid when :meth:`path_free`."""
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    from backend.robot import UR10E

    ou.setLogLevel(ou.LOG_NONE)
    ou.RNG.setSeed(int(seed) + 1)
    space = ob.RealVectorStateSpace(6)
    bounds = ob.RealVectorBounds(6)
    for j in range(6):
        bounds.setLow(j, float(UR10E.q_min[j]))
        bounds.setHigh(j, float(UR10E.q_max[j]))
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)

    def arr(state: Any) -> F64:
        return np.array([state[j] for j in range(6)])

    class Edges(ob.MotionValidator):  # type: ignore[misc, unused-ignore]  # OMPL is untyped
        def checkMotion(self, s1: Any, s2: Any, *args: Any) -> bool:
            return check.path_free(np.stack([arr(s1), arr(s2)]))

    si.setStateValidityChecker(lambda s: check.free(arr(s)))
    si.setMotionValidator(Edges(si))
    si.setup()
    ss = og.SimpleSetup(si)
    start, goal = space.allocState(), space.allocState()
    for j in range(6):
        start[j], goal[j] = float(a[j]), float(b[j])
    ss.setStartAndGoalStates(start, goal)
    planner = og.RRTConnect(si)
    planner.setRange(0.6)
    ss.setPlanner(planner)
    if not ss.solve(time_limit_s) or not ss.haveExactSolutionPath():
        return None
    p = ss.getSolutionPath()
    return np.array([arr(p.getState(i)) for i in range(p.getStateCount())])


def _fewest_vertices(check: ConfigurationCheck, path: F64) -> F64:
    """The path's vertices kept greedily: from each, the farthest one it reaches freely."""
    out, i = [path[0]], 0
    while i < len(path) - 1:
        j = len(path) - 1
        while j > i + 1 and not check.path_free(np.stack([path[i], path[j]])):
            j -= 1
        out.append(path[j])
        i = j
    return np.stack(out)


__all__ = ["free_home", "home_configuration", "joint_path_to"]
