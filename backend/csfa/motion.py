"""Robot rules of the CSFA (thesis ch. 3.4.1): tool poses on the surface, the configuration
with the smallest joint motion, joint-space moves and travel through a safe point.

Configurations are (6,) joint angles [rad]; poses ``T_base_tcp`` (4, 4) with the tool z
into the part (SPEC §3: tool z = −outward normal, tool x = direction of travel).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from backend.core.arrays import F64
from backend.core.transforms import make_T
from backend.hardware import Robot, RobotState
from backend.planning import sample_trajectory, time_parameterize
from backend.robot import UR10E, RobotDescription, ToolCalibration, ik_tcp, nearest_solution

from .errors import CsfaError
from .geometry import tangent_frame

ConfigFilter = Callable[[F64], NDArray[np.bool_]]
"""Collision rule: configurations (K, 6) [rad] → (K,) True where admissible."""


def tool_pose(p: ArrayLike, n: ArrayLike, travel: ArrayLike, standoff_m: float) -> F64:
    """Tcp pose (4, 4) over a surface point: origin ``p + standoff·n``, z = −n, x along the
    travel direction projected into the tangent plane.

    Args:
        p: Surface point (3,) [m, base].
        n: Outward normal (3,).
        travel: Direction of travel (3,) (any length; Gram–Schmidt against ``n``).
        standoff_m: Distance of the tcp above the surface along ``n`` [m].
    """
    nn = np.asarray(n, dtype=np.float64)
    nn = nn / np.linalg.norm(nn)
    x, _ = tangent_frame(nn, travel)
    z = -nn
    R = np.stack([x, np.cross(z, x), z], axis=1)
    return make_T(R, np.asarray(p, dtype=np.float64) + standoff_m * nn)


class Choice(NamedTuple):
    """The best configuration for each of K poses.

    Attributes:
        q: (K, 6) configurations [rad]; NaN rows where no admissible solution exists.
        motion: (K,) largest joint move from the reference [rad]; inf where none.
    """

    q: F64
    motion: F64


def choose_configurations(
    T_base_tcp: ArrayLike,
    q_ref: ArrayLike,
    tool: ToolCalibration,
    *,
    robot: RobotDescription = UR10E,
    free: ConfigFilter | None = None,
    singular_tol: float = 1e-3,
) -> Choice:
    """Per pose, the IK branch and joint wrap within the joint ranges that moves least from
    ``q_ref`` (largest single joint move), skipping near-singular and inadmissible ones.

    Args:
        T_base_tcp: Poses (K, 4, 4) or (4, 4).
        q_ref: The current configuration (6,) [rad].
        tool: Tool calibration (the tcp on the flange).
        robot: Arm description (joint ranges).
        free: Collision rule over configurations; None admits all.
        singular_tol: Branches this close to a singularity are refused (see ``ik_flange``).
    """
    T = np.asarray(T_base_tcp, dtype=np.float64).reshape(-1, 4, 4)
    K = T.shape[0]
    ik = ik_tcp(T, tool, robot=robot, singular_tol=singular_tol)
    sol = np.where((ik.valid & ~ik.singular)[..., None], ik.q, np.nan)  # (K, 8, 6)
    ref = np.asarray(q_ref, dtype=np.float64)
    # best wrap of every branch on its own: one candidate per branch
    per_branch = nearest_solution(sol[:, :, None, :], ref, robot=robot)  # (K, 8, 6)
    ok = np.all(np.isfinite(per_branch), axis=-1)
    if free is not None and ok.any():
        idx = np.flatnonzero(ok.reshape(-1))
        good = free(per_branch.reshape(-1, 6)[idx])
        flat = ok.reshape(-1)
        flat[idx[~good]] = False
        ok = flat.reshape(K, 8)
    motion = np.where(ok, np.max(np.abs(per_branch - ref), axis=-1), np.inf)
    best = np.argmin(motion, axis=1)
    q = per_branch[np.arange(K), best]
    m = motion[np.arange(K), best]
    q[~np.isfinite(m)] = np.nan
    return Choice(q, m)


def move_joints(
    robot: Robot,
    q_target: ArrayLike,
    *,
    tol_rad: float = 2e-4,
    timeout_s: float = 30.0,
    speed_scale: float = 0.95,
) -> RobotState:
    """Move to a configuration along the joint-space line and wait until at rest there.

    The move is one synchronised trapezoid (:func:`backend.planning.time_parameterize`,
    ``speed_scale`` of the joint limits) streamed as position targets, one per control
    period, so it takes the planned time rather than the position servo's slow tail.

    Raises:
        CsfaError: If the arm is not there ``timeout_s`` of controller time after the plan.
    """
    q = np.asarray(q_target, dtype=np.float64)
    state = robot.state()
    path = np.stack([state.q, q])
    times = time_parameterize(path, scale=speed_scale)
    T = robot.control_period_s
    steps = int(np.ceil(times[-1] / T))
    if steps:
        ts = np.arange(1, steps + 1) * T
        for qk in sample_trajectory(path, times, ts, scale=speed_scale):
            robot.command_joint_positions(qk)
            state = robot.sync()
    robot.command_joint_positions(q)
    for _ in range(int(timeout_s / T)):
        if np.max(np.abs(state.q - q)) < tol_rad and np.max(np.abs(state.qd)) < 1e-3:
            return state
        state = robot.sync()
    raise CsfaError(f"the arm did not reach its target within {timeout_s} s")


def travel(robot: Robot, path: list[F64]) -> RobotState:
    """Move through configurations (each (6,) [rad]) in order, stopping at each."""
    state = robot.state()
    for q in path:
        state = move_joints(robot, q)
    return state


def safe_path(
    q_now: F64,
    T_now: F64,
    T_target: F64,
    tool: ToolCalibration,
    *,
    height_m: float,
    robot: RobotDescription = UR10E,
    free: ConfigFilter | None = None,
) -> list[F64] | None:
    """Joint path that lifts off along the current tool axis, crosses above the part and
    descends onto the target (ch. 3.4.1's safe point), or None if a via pose is
    unreachable.

    Args:
        q_now: Current configuration (6,).
        T_now: Current tcp pose (4, 4).
        T_target: Target tcp pose (4, 4).
        tool: Tool calibration.
        height_m: Lift above each end along its tool axis [m].
        robot: Arm description.
        free: Collision rule.
    """
    up_now, up_target = T_now.copy(), T_target.copy()
    up_now[:3, 3] -= height_m * T_now[:3, 2]
    up_target[:3, 3] -= height_m * T_target[:3, 2]
    path: list[F64] = []
    q = q_now
    for T in (up_now, up_target, T_target):
        c = choose_configurations(T, q, tool, robot=robot, free=free)
        if not np.isfinite(c.motion[0]):
            return None
        q = c.q[0]
        path.append(q)
    return path


__all__ = [
    "Choice",
    "ConfigFilter",
    "choose_configurations",
    "move_joints",
    "safe_path",
    "tool_pose",
    "travel",
]
