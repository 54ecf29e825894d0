"""Exact robot + tool geometry in python-fcl, for ground truth, baselines and the checker.

Owns :func:`fcl_geometry` (one primitive as an FCL shape), :class:`FclRobot` (every body
of the arm and tool as FCL collision objects, posed per configuration) and
:func:`fcl_mesh` (a triangle mesh as an FCL BVH). python-fcl is imported only when one of
them is used.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from backend.robot import UR10E, RobotDescription, ToolCalibration, load_tool_calibration

from .geometry import Primitive, build_sphere_model, frame_poses


def fcl_geometry(p: Primitive) -> Any:
    """The python-fcl shape of a primitive (in its own pose, see ``T_frame_prim``)."""
    import fcl

    if p.kind == "capsule":
        return fcl.Capsule(p.radius, 2.0 * p.half_length)
    return fcl.Box(*(2.0 * p.half_extents))


class FclRobot:
    """Exact robot + tool geometry in python-fcl, for ground truth and baselines.

    Args:
        tool: Tool calibration or name.
        robot: Arm description.
    """

    def __init__(
        self, tool: ToolCalibration | str = "cw_probe", robot: RobotDescription = UR10E
    ) -> None:
        import fcl

        cal = tool if isinstance(tool, ToolCalibration) else load_tool_calibration(tool)
        self.robot = robot
        self.model = build_sphere_model(cal, robot)
        self.objects = [
            fcl.CollisionObject(fcl_geometry(p), fcl.Transform()) for p in self.model.primitives
        ]
        self._fcl: Any = fcl

    def set_configuration(self, q: ArrayLike) -> None:
        """Pose every body for one configuration (6,) [rad]."""
        fcl = self._fcl
        T = frame_poses(np.asarray(q, dtype=np.float64).reshape(1, 6), self.robot)[0]
        for o, p in zip(self.objects, self.model.primitives, strict=True):
            Tk = T[p.frame] @ p.T_frame_prim
            o.setTransform(fcl.Transform(Tk[:3, :3], Tk[:3, 3]))

    def min_distance(self, env: list[Any], *, arm_only: bool = False) -> float:
        """Smallest distance [m] from any body to any environment object (≤ 0 in contact)."""
        fcl = self._fcl
        best = np.inf
        for o, p in zip(self.objects, self.model.primitives, strict=True):
            if arm_only and p.is_tool:
                continue
            for e in env:
                res = fcl.DistanceResult()
                best = min(best, fcl.distance(o, e, fcl.DistanceRequest(), res))
        return float(best)

    def collides(self, env: list[Any], *, margin_m: float = 0.0) -> bool:
        """True when any body touches (or comes within ``margin_m`` of) the environment."""
        fcl = self._fcl
        for o in self.objects:
            for e in env:
                if margin_m > 0:
                    res = fcl.DistanceResult()
                    if fcl.distance(o, e, fcl.DistanceRequest(), res) <= margin_m:
                        return True
                elif fcl.collide(o, e, fcl.CollisionRequest(), fcl.CollisionResult()):
                    return True
        return False


def fcl_mesh(vertices: ArrayLike, triangles: ArrayLike) -> Any:
    """A python-fcl collision object (BVH) of a triangle mesh in the base frame.

    Args:
        vertices: (V, 3) vertex positions in the base frame [m].
        triangles: (F, 3) vertex indices of each triangle.
    """
    import fcl

    m = fcl.BVHModel()
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(triangles, dtype=np.int64)
    m.beginModel(V.shape[0], F.shape[0])
    m.addSubModel(V, F)
    m.endModel()
    return fcl.CollisionObject(m, fcl.Transform())
