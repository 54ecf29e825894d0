"""A minimal force-guarded press and slide, for tests and the physics benchmark.

This is not the scan controller (``backend/control`` owns Alg. 4); it is the simplest loop
that exercises the contact: approach along tool z until a force is felt, then hold the
normal force with a PI law on the tool-z speed while optionally sliding along tool x.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import trimesh
from numpy.typing import ArrayLike

from backend.core.arrays import F64
from backend.core.transforms import make_T
from backend.robot import ik_tcp, nearest_solution

from .errors import PhysicsError
from .physics_cell import PhysicsCell
from .robot import SimRobot
from .surface import closest_surface_points

#: A comfortable elbow-up, wrist-down reference configuration [rad].
Q_REF = np.array([0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0])


def surface_frame(mesh_base: trimesh.Trimesh, near_base: ArrayLike) -> tuple[F64, F64]:
    """Closest true-surface point (3,) to ``near_base`` and its outward normal (3,)."""
    p, _, tri = closest_surface_points(mesh_base, np.asarray(near_base, float)[None])
    return p[0], np.asarray(mesh_base.face_normals[tri[0]], dtype=np.float64)


def tool_pose_over(point_base: F64, normal_base: F64, standoff_m: float) -> F64:
    """TCP pose (4, 4) ``standoff_m`` above a surface point, tool z = -normal (SPEC §3)."""
    z = -np.asarray(normal_base, dtype=np.float64)
    z /= np.linalg.norm(z)
    ref = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(ref, z)
    x /= np.linalg.norm(x)
    return make_T(np.stack([x, np.cross(z, x), z], axis=1), point_base - standoff_m * z)


def configuration_for(T_base_tcp: F64, cell: PhysicsCell, q_ref: F64 = Q_REF) -> F64:
    """IK branch (6,) [rad] of a tcp pose closest to ``q_ref``.

    Raises:
        PhysicsError: The pose is unreachable.
    """
    res = ik_tcp(T_base_tcp, cell.tool)
    q = nearest_solution(res.q[0], q_ref)
    if not np.all(np.isfinite(q)):
        raise PhysicsError(f"tcp pose at {T_base_tcp[:3, 3].round(3).tolist()} is unreachable")
    return np.asarray(q, dtype=np.float64)


@dataclass(frozen=True)
class PressLog:
    """Telemetry of :func:`press_and_slide`, one row per control period.

    Attributes:
        t_s: Time (T,) [s].
        wrench_tcp: Measured wrench (T, 6) in the tcp frame.
        normal_force_n: Ground-truth normal force (T,) [N].
        tcp_base: TCP positions (T, 3) [m].
        touched_at_s: Time the guard tripped [s] (NaN if never).
        q: Joint positions (T, 6) [rad] after each period (None if not recorded).
    """

    t_s: F64
    wrench_tcp: F64
    normal_force_n: F64
    tcp_base: F64
    touched_at_s: float
    q: F64 | None = None


def press_and_slide(
    robot: SimRobot,
    *,
    duration_s: float,
    force_n: float = 50.0,
    approach_m_s: float = 0.01,
    guard_n: float = 2.0,
    slide_m_s: float = 0.0,
    slide_after_s: float = 0.0,
    kp: float = 2e-3,
    ki: float = 2.5e-2,
    max_speed_m_s: float = 0.02,
) -> PressLog:
    """Force-guarded descent along tool z, PI on the normal force, optional slide along tool x.

    The normal force is read as ``-Fz`` of the wrench (pressing reads Fz < 0).

    Args:
        robot: The simulated robot, tool above the surface.
        duration_s: Simulated time to run [s].
        force_n: Target normal force [N].
        approach_m_s: Approach speed before the guard trips [m/s].
        guard_n: Force that ends the approach [N].
        slide_m_s: Tangential speed along tool x once ``slide_after_s`` has passed since touch.
        slide_after_s: Settling time before sliding [s].
        kp: Proportional gain [m/s per N].
        ki: Integral gain [m/s per N·s].
        max_speed_m_s: Clamp on the tool-z speed [m/s].
    """
    T = robot.control_period_s
    n = round(duration_s / T)
    t = np.zeros(n)
    W = np.zeros((n, 6))
    fn = np.zeros(n)
    P = np.zeros((n, 3))
    Q = np.zeros((n, 6))
    touched_at = math.nan
    integ = 0.0
    contacts = robot.cell.contacts
    state = robot.state()
    twist = np.zeros(6)
    for k in range(n):
        f = -float(state.wrench_tcp[2])
        if touched_at != touched_at:  # NaN: still approaching
            vz = approach_m_s
            if f > guard_n:
                touched_at = state.t_s
        else:
            e = force_n - f
            integ += e * T
            vz = min(max(kp * e + ki * integ, -max_speed_m_s), max_speed_m_s)
        sliding = touched_at == touched_at and state.t_s - touched_at >= slide_after_s
        vx = slide_m_s if sliding else 0.0
        Tt = state.T_base_tcp
        twist[:3] = Tt[:3, 0] * vx + Tt[:3, 2] * vz  # R @ (vx, 0, vz)
        robot.command_tcp_velocity(twist)
        state = robot.sync()
        t[k] = state.t_s
        W[k] = state.wrench_tcp
        fn[k] = contacts.normal_force_n
        P[k] = state.T_base_tcp[:3, 3]
        Q[k] = state.q
    return PressLog(t, W, fn, P, float(touched_at), Q)
