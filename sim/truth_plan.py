"""Plans on the *true* surface: ground-truth scan fixtures for tests and demos.

:func:`truth_raster_plan` lays a snake raster of tool poses on the simulated part's
analytic surface (no capture, no planner) in the ``plan.json`` subset of
docs/scan-format.md; :func:`start_configuration` is where the simulated robot starts a
scan of a plan.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from backend.core.arrays import F64
from backend.core.transforms import make_T, rotate_vectors, transform_points
from backend.formats import WAYPOINT_PLAN_FORMAT, WaypointPlanDocument
from backend.robot import ik_tcp
from backend.robot import nearest_solution as _nearest

from .cell import SimCell, reference_configuration
from .errors import SimError


def truth_raster_plan(
    cell: SimCell,
    *,
    center_part: ArrayLike,
    size_m: tuple[float, float],
    spacing_m: float = 0.02,
    step_m: float = 0.005,
    standoff_m: float = 0.02,
    up_part: ArrayLike | None = None,
) -> dict[str, Any]:
    """A raster of tool poses on the *true* surface (a ground-truth test/demo fixture).

    Lines run along the tangent frame's x at ``center_part``, ``spacing_m`` apart along y,
    snake ordered, waypoints every ``step_m``. The result follows docs/scan-format.md's
    plan subset: ``waypoints`` (p, n, segment), ``tool_poses``, ``joint_path`` and
    ``approach.joint_path`` (from :data:`Q_REF`-nearest configurations).

    Args:
        cell: The cell.
        center_part: ROI centre (3,) in the part frame (near the surface).
        size_m: ROI extent (along x, along y) of the tangent frame [m].
        spacing_m: Line spacing [m].
        step_m: Waypoint step [m].
        standoff_m: Approach standoff above the first waypoint [m].
        up_part: Optional up hint (3,) for the tangent frame (its y).
    """
    part = cell.world.part
    at = [float(v) for v in np.asarray(center_part, dtype=np.float64).reshape(3)]
    up = None if up_part is None else [float(v) for v in np.asarray(up_part, float).reshape(3)]
    T_pf = part.frame_at(at, up=up)
    nx = round(size_m[0] / step_m) + 1
    ny = round(size_m[1] / spacing_m) + 1
    xs = np.linspace(-size_m[0] / 2, size_m[0] / 2, nx)
    ys = np.linspace(-size_m[1] / 2, size_m[1] / 2, ny)
    T_bp = cell.T_base_part
    pts, nrm, seg, travel = [], [], [], []
    for j, y in enumerate(ys):
        x = xs if j % 2 == 0 else xs[::-1]
        ab = np.column_stack([x, np.full(nx, y)])
        p_part = part.lift(T_pf, ab)
        n_part = part.normals(part.uv_of(p_part))
        pts.append(transform_points(T_bp, p_part))
        nrm.append(rotate_vectors(T_bp, n_part))
        seg.append(np.full(nx, j))
        d = rotate_vectors(T_bp, T_pf[:3, 0][None])[0] * (1.0 if j % 2 == 0 else -1.0)
        travel.append(np.tile(d, (nx, 1)))
    P, N, S, D = (np.concatenate(a) for a in (pts, nrm, seg, travel))
    z = -N
    x = D - (D * z).sum(axis=1, keepdims=True) * z
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=2)
    T = np.tile(np.eye(4), (len(P), 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = P
    q_path = []
    q_prev = reference_configuration(P[0])
    for Ti in T:
        q = _nearest(ik_tcp(Ti, cell.tool).q[0], q_prev)
        if not np.all(np.isfinite(q)):
            raise SimError(f"raster pose at {Ti[:3, 3].round(3).tolist()} is unreachable")
        q_path.append(q)
        q_prev = q
    T_stand = T[0].copy()
    T_stand[:3, 3] -= standoff_m * T[0][:3, 2]
    q_stand = _nearest(ik_tcp(T_stand, cell.tool).q[0], q_path[0])
    T_home = T[0].copy()
    T_home[:3, 3] -= 0.2 * T[0][:3, 2]
    q_home = _nearest(ik_tcp(T_home, cell.tool).q[0], q_path[0])
    doc = WaypointPlanDocument.model_validate(
        {
            "format": WAYPOINT_PLAN_FORMAT,
            "source": "truth_raster_plan (ground-truth fixture)",
            "frame": "base",
            "waypoints": [
                {"p": p.tolist(), "n": n.tolist(), "segment": int(s)}
                for p, n, s in zip(P, N, S, strict=True)
            ],
            "tool_poses": T.tolist(),
            "joint_path": np.asarray(q_path).tolist(),
            "approach": {"joint_path": [q_home.tolist(), q_stand.tolist()]},
            "roi": {
                "T_part_frame": T_pf.tolist(),
                "size_m": [float(size_m[0]), float(size_m[1])],
            },
        }
    )
    return doc.model_dump(mode="json", exclude_none=True)


def start_configuration(cell: SimCell, plan: Any, standoff_m: float = 0.05) -> F64:
    """Where a scan of ``plan`` (a ``backend.control.ScanPlan``) starts (6,) [rad].

    The plan's approach start if it has one; else the configuration ``standoff_m`` back
    along the tool axis from the first tool pose, on the branch of the first joint-path
    configuration (a planner plan whose approach could not be planned).
    """
    if len(plan.approach):
        return np.asarray(plan.approach[0], dtype=np.float64)
    T = (
        plan.tool_poses[0].copy()
        if plan.tool_poses is not None
        else make_T(np.eye(3), plan.points_base[0])
    )
    T[:3, 3] -= standoff_m * T[:3, 2]
    ref = plan.joint_path[0] if plan.joint_path is not None else reference_configuration(T[:3, 3])
    q = _nearest(ik_tcp(T, cell.tool).q[0], ref)
    if not np.all(np.isfinite(q)):
        raise SimError("no configuration above the plan's first waypoint")
    return np.asarray(q, dtype=np.float64)


__all__ = ["start_configuration", "truth_raster_plan"]
