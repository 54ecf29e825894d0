"""Approach from the current configuration to the scan's start (SPEC §5.5).

The approach ends at the *standoff* configuration: the tool held ``standoff_m`` back along
its z axis from the first waypoint, on the branch of the first waypoint's configuration.
From there the executor couples straight along the tool axis onto the surface (that
descent is checked here too, with the contact patch left out for the tool bodies). The
move itself is the joint line when it is free, else OMPL RRT-Connect
(:func:`backend.planning.motion.connect`), time-parameterised within a fraction of the
joint limits.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypedDict, Unpack

import numpy as np
from numpy.typing import ArrayLike

from backend.core.arrays import F64
from backend.robot import UR10E, RobotDescription

from .collision import CollisionChecker
from .errors import NoPlanError
from .motion import (
    SPEED_SCALE,
    connect,
    time_parameterize,
)
from .transfers import check_lift, standoff_states

RESOLUTION_RAD = 0.005
"""Default largest joint step between checked states of an approach [rad]."""


class ApproachOptions(TypedDict, total=False):
    """Keyword options of :func:`plan_approach` (see there), passed on by
    :func:`plan_start_approach`."""

    resolution_rad: float
    rrt_time_s: float
    seed: int
    robot: RobotDescription
    speed_scale: float


@dataclass(frozen=True)
class Approach:
    """A collision-free joint path with timing.

    Attributes:
        path: (K, 6) path vertices from the current to the standoff configuration [rad].
        times: (K,) arrival time at each vertex [s] (at rest there).
        used_rrt: True when the straight line was blocked and RRT-Connect planned.
        checked_resolution_rad: Largest joint step between checked states [rad].
        standoff_m: Distance of the last vertex's tcp from the first waypoint, back along
            the tool axis [m] (0 when the path ends on the waypoint).
    """

    path: F64
    times: F64
    used_rrt: bool
    checked_resolution_rad: float
    standoff_m: float = 0.0

    @property
    def duration_s(self) -> float:
        """Time of the move [s] (arrival at the last vertex)."""
        return float(self.times[-1])

    @property
    def length_rad(self) -> float:
        """Summed joint-space length of the path [rad]."""
        return float(np.linalg.norm(np.diff(self.path, axis=0), axis=1).sum())


def plan_approach(
    checker: CollisionChecker,
    q_from: ArrayLike,
    q_to: ArrayLike,
    *,
    resolution_rad: float = RESOLUTION_RAD,
    rrt_time_s: float = 2.0,
    seed: int = 0,
    robot: RobotDescription = UR10E,
    speed_scale: float = SPEED_SCALE,
) -> Approach:
    """Collision-free joint path q_from → q_to (both (6,) [rad]) with timing.

    Raises:
        NoPlanError: if an end is in collision or RRT-Connect finds no path in time.
    """
    a = np.asarray(q_from, dtype=np.float64)
    b = np.asarray(q_to, dtype=np.float64)
    for q, label in ((a, "current"), (b, "start")):
        if np.any(q < robot.q_min - 1e-9) or np.any(q > robot.q_max + 1e-9):
            raise NoPlanError(f"the {label} configuration is outside the joint ranges")
    ends = checker.check(np.stack([a, b]))
    names = checker.body_names
    for k, label in enumerate(("current", "start")):
        if ends.collides[k]:
            raise NoPlanError(
                f"the {label} configuration is in collision ({names[int(ends.body[k])]}); "
                "no approach exists"
            )
    c = connect(
        checker, a, b, resolution_rad=resolution_rad, rrt_time_s=rrt_time_s, seed=seed, robot=robot
    )
    if c is None:
        raise NoPlanError(
            f"neither the joint line nor RRT-Connect ({rrt_time_s:g} s) found a "
            "collision-free approach"
        )
    times = time_parameterize(c.path, robot, scale=speed_scale)
    return Approach(c.path, times, c.used_rrt, resolution_rad)


def plan_start_approach(
    checker: CollisionChecker,
    q_from: ArrayLike,
    T_base_tcp: F64,
    q_start: F64,
    *,
    standoff_m: float,
    **options: Unpack[ApproachOptions],
) -> Approach:
    """Approach to the standoff configuration above the first waypoint.

    Args:
        checker: The collision checker.
        q_from: (6,) current configuration [rad].
        T_base_tcp: (4, 4) the first waypoint's tool pose.
        q_start: (6,) its configuration [rad].
        standoff_m: Standoff back along the tool axis [m]; the descent from there onto
            the waypoint is checked with the contact patch.
        **options: Those of :func:`plan_approach`, with its defaults.

    Raises:
        NoPlanError: when the standoff pose has no IK on the start's branch, the descent
            collides, or no path to the standoff configuration is found.
    """
    robot = options.get("robot", UR10E)
    resolution_rad = options.get("resolution_rad", RESOLUTION_RAD)
    up = standoff_states(checker, T_base_tcp, np.asarray(q_start, float), standoff_m, robot=robot)
    if up is None:
        raise NoPlanError(
            f"the pose {standoff_m * 1e3:.0f} mm above the first waypoint is out of reach "
            "on the start configuration's branch"
        )
    if not check_lift(checker, up, T_base_tcp[:3, 3], resolution_rad):
        raise NoPlanError("the descent onto the first waypoint collides")
    ap = plan_approach(checker, q_from, up[-1], **options)
    return Approach(ap.path, ap.times, ap.used_rrt, resolution_rad, float(standoff_m))
