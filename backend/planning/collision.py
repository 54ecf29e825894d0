"""Batched, conservative collision pre-check of robot + tool against the capture's cloud.

Owns :class:`CollisionChecker` and its :class:`CollisionResult`. Three stages, each run
only on what the previous could not clear (:class:`~backend.planning.cloud_check.CloudCheck`):

1. each primitive's bounding sphere against a distance field of the cloud
   (:mod:`backend.planning.distance_field`: a voxel grid holding, near the cloud, the
   exact distance from each voxel centre to the nearest cloud point, elsewhere
   ``scipy.ndimage.distance_transform_edt`` bounds), as a *lower bound* on the true
   distance to the nearest cloud point (1-Lipschitz: ``d(x) ≥ d(c) − |x − c|``);
2. the primitive's cover spheres against the same bounds (an upper bound inside the
   primitive's inner ball is a certain collision);
3. for spheres still in doubt the exact nearest cloud point (k-d tree, all spheres of
   a batch in one query), then exact point-to-primitive distances for the cloud points
   near the few spheres whose nearest point falls between the primitive's inner ball
   and its cover sphere. The cloud is represented by the centres of a fine voxel grid
   (:class:`~backend.planning.exact_cloud.ExactCloud`), the grid's half-diagonal added
   to the margin.

Because the bounds only ever under-estimate distances and the spheres contain their
primitives, no configuration within ``margin_m`` of the cloud is passed as free.
Self-collision is tested the same way between bodies at least three links apart, with
FCL (python-fcl) as the exact stage (:class:`~backend.planning.self_collision.SelfCollision`).
Tool bodies may exclude a *contact patch*: cloud points within ``patch_radius_m`` of the
waypoint the probe touches.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from backend.core.arrays import F64
from backend.robot import UR10E, RobotDescription, ToolCalibration, load_tool_calibration

from .cloud_check import CloudCheck, Occupancy
from .distance_field import DistanceField, build_distance_field
from .errors import PlanInputError
from .exact_cloud import ExactCloud
from .geometry import FLANGE, SphereModel, build_sphere_model, frames_fast
from .primitive_table import PrimitiveTable
from .self_collision import SelfCollision


class CollisionResult(NamedTuple):
    """Outcome of a batch check.

    Attributes:
        collides: (N,) True where a body is within the margin of the cloud or of itself.
        body: (N,) index of a colliding primitive (−1 where free).
        self_collision: (N,) True where the collision is between robot bodies.
    """

    collides: NDArray[np.bool_]
    body: NDArray[np.int64]
    self_collision: NDArray[np.bool_]


class CollisionChecker:
    """Robot + tool against an environment point cloud and itself.

    Args:
        env_points: (N, 3) environment cloud in the base frame [m] (everything the
            capture saw: part, supports, floor).
        tool: Tool calibration or name.
        robot: Arm description.
        margin_m: Safety margin to the environment [m].
        self_margin_m: Safety margin between robot bodies [m].
        voxel_m: Distance-field voxel [m].
        exact_voxel_m: Voxel of the point set used by the exact stage [m]; its
            half-diagonal is added to the margin everywhere (conservative).
        band_m: Voxel centres this close to the cloud hold exact distances [m].
        patch_radius_m: Cloud points this close to the contact waypoint are ignored for
            tool bodies when a patch centre is given [m].
        reach_m: Cloud points farther than this from the base cannot be touched and are
            dropped [m].
        free_space: Free-space carving of the capture's depth image
            (:class:`~backend.planning.freespace.FreeSpace`): space behind the observed
            surface (and past the image's edge, behind the border's depth) counts as
            occupied. ``None``: only the cloud is the environment.
        carve_margin_m: Safety margin to that carved (unseen) space [m]; next to the
            seen surface ``margin_m`` to the cloud still applies.
        cloud_in_view: ``env_points`` are the points of the depth image ``free_space``
            holds (its ``clear`` test then bounds the distance to the cloud too, and no
            distance field is built).
    """

    def __init__(
        self,
        env_points: ArrayLike,
        *,
        tool: ToolCalibration | str = "cw_probe",
        robot: RobotDescription = UR10E,
        margin_m: float = 0.01,
        self_margin_m: float = 0.005,
        voxel_m: float = 0.01,
        exact_voxel_m: float = 0.003,
        band_m: float = 0.03,
        patch_radius_m: float = 0.035,
        reach_m: float = 1.75,
        free_space: Occupancy | None = None,
        carve_margin_m: float = 0.0,
        cloud_in_view: bool = False,
    ) -> None:
        if margin_m < 0 or self_margin_m < 0:
            raise PlanInputError("margins must be >= 0 m", field="margin_m")
        self.tool = tool if isinstance(tool, ToolCalibration) else load_tool_calibration(tool)
        self.robot = robot
        self.model: SphereModel = build_sphere_model(self.tool, robot)
        self.margin_m = float(margin_m)
        self.self_margin_m = float(self_margin_m)
        self.patch_radius_m = float(patch_radius_m)
        self.free_space = free_space
        self.carve_margin_m = float(carve_margin_m)
        cloud = ExactCloud.build(env_points, reach_m=reach_m, voxel_m=exact_voxel_m)
        self.exact_points = cloud.centres
        """(V, 3) centres of the exact stage's voxels [m, base frame]."""
        self.exact_slack = cloud.slack
        """Half-diagonal of an exact voxel [m] (added to the margin)."""
        self.points = cloud.points
        """(N, 3) the cloud's points within reach [m, base frame], grouped by voxel."""
        model = self.model
        image_mode = bool(cloud_in_view) and hasattr(free_space, "clear")
        self.field: DistanceField | None = None
        if not image_mode:
            # far from the cloud the bounds come from the box; pad for the cover spheres
            pad = float(model.radius.max()) + margin_m + self.exact_slack + 2 * voxel_m
            self.field = build_distance_field(
                self.exact_points, voxel_m=voxel_m, pad_m=pad, band_m=band_m, tree=cloud.tree
            )
        self._table = PrimitiveTable.build(model)
        table = self._table
        # The base link never moves: whatever it stands on (floor, pedestal) it touches in
        # every configuration, so it takes part in self-collision only.
        self._arm_prims = ~table.is_tool & (table.frame != 0)
        self._env_prims = table.frame != 0
        self._self = SelfCollision(table)
        self.stats = {
            "configs": 0,
            "stage2": 0,
            "stage3_spheres": 0,
            "stage3_exact_spheres": 0,
            "self_exact": 0,
            "carved": 0,
        }
        self._env = CloudCheck(
            table=table,
            cloud=cloud,
            field=self.field,
            free_space=free_space,
            image_mode=image_mode,
            margin_m=self.margin_m,
            carve_margin_m=self.carve_margin_m,
            patch_radius_m=self.patch_radius_m,
            tool_axis=self.tool.T_flange_tcp[:3, 2],
            stats=self.stats,
        )

    @property
    def body_names(self) -> tuple[str, ...]:
        """Name of each primitive (the ``body`` index of a :class:`CollisionResult`)."""
        return self.model.names

    def check(
        self,
        q: ArrayLike,
        *,
        patch_centers: ArrayLike | None = None,
        tool_env: bool = True,
        self_check: bool = True,
        chunk: int = 4096,
    ) -> CollisionResult:
        """Check configurations (N, 6) [rad].

        Args:
            q: Joint configurations.
            patch_centers: (N, 3) contact waypoint per configuration; cloud points
                within ``patch_radius_m`` of it are ignored for tool bodies.
            tool_env: Test tool bodies against the cloud (off when the caller checks the
                tool pose once per waypoint with :meth:`check_tool`).
            self_check: Test self-collision.
            chunk: Configurations per vectorised batch.
        """
        Q = np.asarray(q, dtype=np.float64).reshape(-1, 6)
        patch = _patch_array(patch_centers)
        n = Q.shape[0]
        out_c = np.zeros(n, dtype=bool)
        out_b = np.full(n, -1, dtype=np.int64)
        out_s = np.zeros(n, dtype=bool)
        mask = self._env_prims if tool_env else self._arm_prims
        all_prims = np.arange(len(self.model.primitives))
        for s in range(0, n, chunk):
            T = frames_fast(Q[s : s + chunk], self.robot)
            bc = self._table.bound_centres(T, all_prims)
            pc = None if patch is None else patch[s : s + chunk]
            c, b = self._env.check(T, mask, pc, bc)
            if self_check:
                sc, sb = self._self.check(T, bc, self.self_margin_m, self.stats)
                new = sc & ~c
                b[new] = sb[new]
                out_s[s : s + chunk] = new
                c |= sc
            out_c[s : s + chunk], out_b[s : s + chunk] = c, b
        self.stats["configs"] += n
        return CollisionResult(out_c, out_b, out_s)

    def check_tool(
        self, T_base_flange: ArrayLike, *, patch_centers: ArrayLike | None = None
    ) -> CollisionResult:
        """Tool bodies only, at flange poses (N, 4, 4), against the cloud (no self test)."""
        Tf = np.asarray(T_base_flange, dtype=np.float64).reshape(-1, 4, 4)
        T = np.broadcast_to(np.eye(4)[:3], (8, Tf.shape[0], 3, 4)).copy()
        T[FLANGE] = Tf[:, :3]
        c, b = self._env.check(T, self._table.is_tool, _patch_array(patch_centers))
        return CollisionResult(c, b, np.zeros_like(c))

    def free(self, q: ArrayLike, **kwargs: Any) -> NDArray[np.bool_]:
        """(N,) True where configurations are collision-free (see :meth:`check`)."""
        return ~self.check(q, **kwargs).collides


def _patch_array(patch_centers: ArrayLike | None) -> F64 | None:
    """Contact points as (N, 3) floats [m], or None."""
    if patch_centers is None:
        return None
    return np.asarray(patch_centers, dtype=np.float64).reshape(-1, 3)
