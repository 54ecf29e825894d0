"""Transfers between sweeps: lift along the tool axis, a joint-space move, descend.

A transfer leads from a waypoint ``a`` (the tool in contact, configuration ``q_a``) to a
waypoint ``b`` (configuration ``q_b``): the tool lifts straight back along its z axis by
the standoff, the arm moves along a joint-space polyline to the configuration that holds
the tool the standoff above ``b`` (the straight joint line when it is free, else
RRT-Connect), and the tool descends along its z axis onto ``b`` (the executor couples
force-guarded on that line). The lift and the descent are checked on the inverse
kinematics of poses along the tool axis (same branch as the waypoint's configuration),
with the tool's contact patch left out for the tool bodies; the move between them is
checked without it. When the standoff configurations themselves are blocked (a tool
corner near a concave surface), the standoff is raised.

``kind`` says why the transfer exists: ``"line"`` — the next segment starts too far away to
slide there in contact (or the slide is blocked); ``"reconfiguration"`` — the chain of
configurations broke (Alg. 3) and the arm changes IK branch or joint wrap in the air.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from backend.core.arrays import F64
from backend.core.transforms import invert_T
from backend.robot import UR10E, RobotDescription, ik_flange, nearest_solution

from .collision import CollisionChecker
from .motion import SPEED_SCALE, connect, densify, time_parameterize

TransferKind = Literal["line", "reconfiguration"]
STANDOFF_FACTORS: tuple[float, ...] = (1.0, 2.0, 3.0)
"""Multiples of the standoff tried when the lift or descent is blocked."""


@dataclass(frozen=True)
class Transfer:
    """A lift–move–descend between two waypoints of the plan.

    Attributes:
        before: Position (in the plan's kept waypoints) of the waypoint it leads to; it
            starts at the waypoint before that one.
        kind: ``"line"`` or ``"reconfiguration"`` (see the module docstring).
        standoff_m: Lift and descent height along the tool axis [m].
        path: (P, 6) joint path [rad] from the lifted configuration above waypoint
            ``before − 1`` to the standoff configuration above waypoint ``before``.
        times: (P,) arrival times [s] (rest at every vertex).
        used_rrt: True when the straight joint line was blocked.
    """

    before: int
    kind: TransferKind
    standoff_m: float
    path: F64
    times: F64
    used_rrt: bool

    @property
    def duration_s(self) -> float:
        """Time of the joint-space move [s] (lift and descent not included)."""
        return float(self.times[-1])


def standoff_states(
    checker: CollisionChecker,
    T_base_tcp: F64,
    q: F64,
    standoff_m: float,
    *,
    step_m: float = 0.005,
    robot: RobotDescription = UR10E,
) -> F64 | None:
    """Configurations (n, 6) along the tool axis from a waypoint (``q``, at the waypoint)
    to ``standoff_m`` back from it, on ``q``'s branch; None when a pose has no IK there
    or the branch jumps."""
    n = max(int(np.ceil(standoff_m / step_m)), 1) + 1
    s = np.linspace(0.0, standoff_m, n)
    T = np.repeat(T_base_tcp[None], n, axis=0)
    T[:, :3, 3] -= s[:, None] * T_base_tcp[:3, 2]
    ik = ik_flange(T @ invert_T(checker.tool.T_flange_tcp), robot=robot)
    out = nearest_solution(ik.q, np.repeat(q[None], n, axis=0), robot=robot)
    if not np.all(np.isfinite(out)):
        return None
    out[0] = q
    if np.max(np.abs(np.diff(out, axis=0))) > 0.2:  # a branch change, not a lift
        return None
    return np.asarray(out)


def check_lift(
    checker: CollisionChecker,
    states: F64,
    contact_point: F64,
    resolution_rad: float,
) -> bool:
    """True when a lift (or, reversed, a descent) is free with the contact patch at the
    waypoint left out for the tool bodies."""
    S, _, _ = densify(states, resolution_rad)
    patch = np.broadcast_to(contact_point, (S.shape[0], 3))
    return bool(np.all(checker.free(S, patch_centers=patch)))


def free_lift(
    checker: CollisionChecker,
    T_base_tcp: F64,
    q: F64,
    standoff_m: float,
    *,
    resolution_rad: float = 0.005,
    robot: RobotDescription = UR10E,
) -> F64 | None:
    """The lift (reversed: the descent) at a waypoint when it is free: its configurations
    (n, 6) from the waypoint to the standoff; None when it has no IK on ``q``'s branch, the
    standoff configuration collides (no patch) or the lift does (patch at the waypoint)."""
    up = standoff_states(checker, T_base_tcp, q, standoff_m, robot=robot)
    if up is None or not checker.free(up[-1:])[0]:
        return None
    if not check_lift(checker, up, T_base_tcp[:3, 3], resolution_rad):
        return None
    return up


def connect_lifts(
    checker: CollisionChecker,
    up_a: F64,
    up_b: F64,
    *,
    before: int,
    kind: TransferKind,
    standoff_m: float,
    resolution_rad: float = 0.005,
    rrt_time_s: float = 0.5,
    seed: int = 0,
    robot: RobotDescription = UR10E,
    speed_scale: float = SPEED_SCALE,
) -> Transfer | None:
    """The transfer between two free lifts (:func:`free_lift`): the joint line between
    their standoff configurations, else RRT-Connect; None when neither is found."""
    c = connect(
        checker,
        up_a[-1],
        up_b[-1],
        resolution_rad=resolution_rad,
        rrt_time_s=rrt_time_s,
        seed=seed,
        robot=robot,
    )
    if c is None:
        return None
    return Transfer(
        before=before,
        kind=kind,
        standoff_m=float(standoff_m),
        path=c.path,
        times=time_parameterize(c.path, robot, scale=speed_scale),
        used_rrt=c.used_rrt,
    )


def plan_transfer(
    checker: CollisionChecker,
    T_a: F64,
    q_a: F64,
    T_b: F64,
    q_b: F64,
    *,
    before: int,
    kind: TransferKind,
    standoff_m: float = 0.02,
    standoffs: tuple[float, ...] = STANDOFF_FACTORS,
    resolution_rad: float = 0.005,
    rrt_time_s: float = 0.5,
    seed: int = 0,
    robot: RobotDescription = UR10E,
    speed_scale: float = SPEED_SCALE,
) -> Transfer | None:
    """A checked transfer from waypoint a (pose T_a, configuration q_a) to b, or None.

    Tries the standoff ``standoff_m`` times each factor of ``standoffs`` in turn; for
    each, the lift above a, the descent onto b and then the move between them (line,
    else RRT-Connect within ``rrt_time_s``) must be free.
    """
    for factor in standoffs:
        s = standoff_m * factor
        kw = {"resolution_rad": resolution_rad, "robot": robot}
        up_a = free_lift(checker, T_a, q_a, s, **kw)  # type: ignore[arg-type]
        if up_a is None:
            continue
        up_b = free_lift(checker, T_b, q_b, s, **kw)  # type: ignore[arg-type]
        if up_b is None:
            continue
        tr = connect_lifts(
            checker,
            up_a,
            up_b,
            before=before,
            kind=kind,
            standoff_m=s,
            resolution_rad=resolution_rad,
            rrt_time_s=rrt_time_s,
            seed=seed,
            robot=robot,
            speed_scale=speed_scale,
        )
        if tr is not None:
            return tr
    return None
