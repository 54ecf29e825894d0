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


def hermite_duration(
    dq: F64, v0: F64, v1: F64, v_lim: F64, a_lim: F64, period_s: float, *, max_s: float = 10.0
) -> float:
    """Shortest duration [s], a whole number of control periods, of the cubic Hermite
    segment that moves every joint by ``dq`` from speed ``v0`` to speed ``v1`` within the
    speed and acceleration bounds.

    The acceleration of a cubic is linear in time, so it peaks at an end
    (``6·dq/D² − (4·v0 + 2·v1)/D`` and ``−6·dq/D² + (2·v0 + 4·v1)/D``); the speed peaks at
    an end or where the acceleration crosses zero.

    Args:
        dq: Joint displacements (6,) [rad].
        v0: Joint speeds at the start (6,) [rad/s].
        v1: Joint speeds at the end (6,) [rad/s].
        v_lim: Speed bounds (6,) [rad/s].
        a_lim: Acceleration bounds (6,) [rad/s²].
        period_s: Control period [s].
        max_s: Longest duration tried [s].

    Returns:
        The duration [s]; inf if none up to ``max_s`` keeps the limits.
    """
    D = (np.arange(1, int(np.ceil(max_s / period_s)) + 1) * period_s)[:, None]
    a0 = 6.0 * dq / D**2 - (4.0 * v0 + 2.0 * v1) / D
    a1 = -6.0 * dq / D**2 + (2.0 * v0 + 4.0 * v1) / D
    da = a1 - a0
    with np.errstate(divide="ignore", invalid="ignore"):
        ts = np.where(da != 0.0, -a0 / da, -1.0)  # fraction of D where the speed peaks
        vpk = np.where((ts > 0.0) & (ts < 1.0), v0 + 0.5 * a0 * ts * D, 0.0)
    ok = np.all((np.abs(a0) <= a_lim) & (np.abs(a1) <= a_lim) & (np.abs(vpk) <= v_lim), axis=1)
    if not ok.any():
        return float("inf")
    return float(D[int(np.argmax(ok)), 0])


def _hermite(q0: F64, v0: F64, q1: F64, v1: F64, D: float, t: F64) -> F64:
    """Cubic Hermite positions (T, 6) at times ``t`` (T,) [s] of a segment of duration D."""
    s = (np.asarray(t) / D)[:, None]
    s2, s3 = s * s, s * s * s
    return np.asarray(
        (2 * s3 - 3 * s2 + 1) * q0
        + (s3 - 2 * s2 + s) * D * v0
        + (-2 * s3 + 3 * s2) * q1
        + (s3 - s2) * D * v1
    )


def _trapezoid(q0: F64, q1: F64, period_s: float, speed_scale: float) -> F64:
    """Samples (K, 6), one per control period, of the synchronised rest-to-rest trapezoid
    along the joint-space line (:func:`backend.planning.time_parameterize`)."""
    path = np.stack([q0, q1])
    times = time_parameterize(path, scale=speed_scale)
    steps = int(np.ceil(times[-1] / period_s))
    if not steps:
        return np.zeros((0, 6))
    ts = np.arange(1, steps + 1) * period_s
    return np.asarray(sample_trajectory(path, times, ts, scale=speed_scale))


def _stream(robot: Robot, qs: F64, on_sync: Callable[[int, RobotState], None] | None) -> RobotState:
    """Follow sampled positions (K, 6), one per control period, with speed commands that
    reach each sample at its period's end (exact tracking within the arm's limits)."""
    T = robot.control_period_s
    state = robot.state()
    for k, qk in enumerate(qs):
        robot.command_joint_velocities((qk - state.q) / T)
        state = robot.sync()
        if on_sync is not None:
            on_sync(k, state)
    return state


def blend_to(
    robot: Robot,
    q_target: ArrayLike,
    v_target: ArrayLike,
    *,
    speed_scale: float = 0.95,
    description: RobotDescription = UR10E,
    pass_fractions: tuple[float, ...] = (1.0, 0.5, 0.0),
    on_sync: Callable[[int, RobotState], None] | None = None,
) -> tuple[RobotState, int]:
    """Move from the current configuration and speed to ``q_target`` arriving at speed
    ``v_target`` (or a fraction of it) without stopping: a cubic Hermite segment in
    joint space, as short as ``speed_scale`` of the joint limits allows.

    The arm keeps its last speed command when this returns: the next move (or
    :func:`move_joints`) must follow before the controller runs on.

    Args:
        robot: The arm.
        q_target: Configuration (6,) [rad] at the segment's end.
        v_target: Joint speeds (6,) [rad/s] there.
        speed_scale: Fraction of the joint speed and acceleration limits to use.
        description: Arm description (limits).
        pass_fractions: Arrival speeds tried, as fractions of ``v_target``: the segment
            is the shortest of them (a sharp turn is quicker arriving slower).
        on_sync: Called as ``(periods_left, state)`` after each of the segment's K
            control periods (``periods_left`` = 0 at the end).

    Returns:
        The state at the end and the number of control periods K.
    """
    q1 = np.asarray(q_target, dtype=np.float64)
    v1 = np.asarray(v_target, dtype=np.float64)
    s = robot.state()
    T = robot.control_period_s
    v_lim, a_lim = description.v_max * speed_scale, description.a_max * speed_scale
    D, v_end = np.inf, v1
    for f in pass_fractions:  # the quickest of the arrival speeds f·v_target
        d = hermite_duration(q1 - s.q, s.qd, f * v1, v_lim, a_lim, T, max_s=min(D, 10.0))
        if d < D:
            D, v_end = d, f * v1
    v1 = v_end
    trapezoid = _trapezoid(s.q, q1, T, speed_scale) if np.max(np.abs(s.qd)) < 1e-3 else None
    if trapezoid is not None and len(trapezoid) * T <= D:
        qs = trapezoid  # from rest, stopping: the synchronised trapezoid is quicker
    elif np.isfinite(D):
        K = round(D / T)
        qs = _hermite(s.q, s.qd, q1, v1, D, np.arange(1, K + 1, dtype=np.float64) * T)
    else:
        raise CsfaError("no joint move within 10 s meets the speed and acceleration limits")
    K = len(qs)

    def tick(k: int, state: RobotState) -> None:
        if on_sync is not None:
            on_sync(K - 1 - k, state)

    return _stream(robot, qs, tick), K


def move_joints(
    robot: Robot,
    q_target: ArrayLike,
    *,
    tol_rad: float = 2e-4,
    timeout_s: float = 30.0,
    speed_scale: float = 0.95,
) -> RobotState:
    """Move to a configuration and wait until at rest there.

    From rest the move is one synchronised trapezoid along the joint-space line
    (:func:`backend.planning.time_parameterize`, ``speed_scale`` of the joint limits);
    from a moving arm (after :func:`blend_to`) a cubic Hermite segment that brakes onto
    the target. Either is streamed as speed commands that reach each period's sample, so
    the move takes the planned time with no servo tail; the arm then holds the target.

    Raises:
        CsfaError: If the arm is not there ``timeout_s`` of controller time after the plan.
    """
    q = np.asarray(q_target, dtype=np.float64)
    state = robot.state()
    T = robot.control_period_s
    if np.max(np.abs(state.qd)) > 1e-3:
        state, _ = blend_to(robot, q, np.zeros(6), speed_scale=speed_scale)
    else:
        state = _stream(robot, _trapezoid(state.q, q, T, speed_scale), None)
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
    "blend_to",
    "choose_configurations",
    "hermite_duration",
    "move_joints",
    "safe_path",
    "tool_pose",
    "travel",
]
