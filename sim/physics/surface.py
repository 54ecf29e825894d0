"""Contact representation of a non-convex part surface: a height field over a tangent plane.

MuJoCo collides a mesh geom by its convex hull, so a curved part (hull side, aerofoil,
bowl) cannot be one mesh geom. Over a patch the scanned surface is a height field
``h(x, y)`` along a chosen outward direction; it is sampled by ray casting the true mesh on
a regular grid and handed to MuJoCo as an ``hfield`` (a continuous piecewise-linear
surface whose vertices lie on the true mesh). Rays that miss (holes, beyond the part)
become a pit below the surface, so a hole stays a hole.

Frames: ``patch`` has its origin on the plane the grid lies in, z along the outward normal;
grid column j ↔ x, row i ↔ y (MuJoCo's hfield layout: row 0 at y = -half_size[1]).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
import trimesh
from numpy.typing import ArrayLike, NDArray

from backend.core.arrays import F64
from backend.core.transforms import invert_T, make_T, transform_points
from backend.robot import RobotDescription, ToolCalibration

from ..world import raycasting_scene
from .errors import PhysicsError

#: Depth of the pit that stands in for a hole or the space beyond the part [m].
HOLE_DEPTH_M = 0.03


@dataclass(frozen=True)
class ContactPatch:
    """Where on the part the height field is laid.

    Attributes:
        center_base: A point (3,) near the scanned region, in the base frame [m].
        normal_base: Outward surface direction (3,) the height field is measured along.
        half_size: Half extents (2,) of the grid in the tangent plane [m].
        cell_m: Grid spacing [m]; the height field's chordal error is κ·cell²/8.
    """

    center_base: F64
    normal_base: F64
    half_size: tuple[float, float] = (0.6, 0.6)
    cell_m: float = 0.004


@dataclass(frozen=True)
class HeightField:
    """A sampled height field ready for MuJoCo.

    Attributes:
        T_base_patch: Patch frame (4, 4); z is the outward normal, z = 0 at ``z_min``.
        half_size: Half extents (2,) of the grid [m] (x, y).
        heights: Elevations (nrow, ncol) along patch z [m], relative to the patch origin;
            holes already filled with the pit depth.
        hit: (nrow, ncol) True where the ray met the true surface.
    """

    T_base_patch: F64
    half_size: tuple[float, float]
    heights: F64
    hit: NDArray[np.bool_]

    @property
    def z_min(self) -> float:
        """Lowest elevation [m] (the pit floor where there are holes)."""
        return float(self.heights.min())

    @property
    def z_range(self) -> float:
        """Elevation span [m] handed to MuJoCo as hfield size[2] (never zero)."""
        return max(float(self.heights.max()) - self.z_min, 1e-4)

    def normalised(self) -> F64:
        """Elevations scaled to [0, 1] (MuJoCo's hfield data)."""
        return (self.heights - self.z_min) / self.z_range


def _tangent_frame(center: F64, normal: F64) -> F64:
    n = normal / np.linalg.norm(normal)
    ref = np.array([0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(ref, n)
    x /= np.linalg.norm(x)
    y = np.cross(n, x)
    return make_T(np.stack([x, y, n], axis=1), center)


def tcp_reach(robot: RobotDescription, tool: ToolCalibration) -> tuple[F64, float]:
    """A sphere (centre (3,) in the base frame [m], radius [m]) holding every tcp position
    the arm can take: the shoulder point, and the arm's link lengths and offsets plus the
    tool's flange-to-tcp distance (a bound, a few cm above the true reach)."""
    links = float(np.abs(robot.a).sum() + np.abs(robot.d[1:]).sum())
    tcp = float(np.linalg.norm(np.asarray(tool.T_flange_tcp)[:3, 3]))
    return np.array([0.0, 0.0, float(robot.d[0])]), links + tcp


def auto_patch(
    mesh_base: trimesh.Trimesh,
    *,
    reach_m: float = 1.4,
    max_half_size: float = 0.75,
    origin_base: ArrayLike = (0.0, 0.0, 0.0),
) -> ContactPatch:
    """A patch over the part surface within the robot's reach.

    The normal is the area-weighted mean outward normal of the faces whose centres lie
    within ``reach_m`` of ``origin_base``; the extent covers their projection. A plan may
    put the tcp anywhere the arm reaches, and where the patch does not reach the probe
    meets no surface: give the tcp's whole reach (:func:`tcp_reach`) and a cap that does
    not cut it.

    Args:
        mesh_base: True part surface in the base frame (outward face normals).
        reach_m: Radius around ``origin_base`` that counts as reachable [m].
        max_half_size: Cap on each half extent [m].
        origin_base: Centre (3,) of the reachable sphere in the base frame [m].

    Raises:
        PhysicsError: No part face lies within reach.
    """
    centres = mesh_base.triangles_center
    near = np.linalg.norm(centres - np.asarray(origin_base, dtype=np.float64), axis=1) < reach_m
    if not np.any(near):
        raise PhysicsError(
            f"no part surface within {reach_m} m of the robot base; give a ContactPatch"
        )
    area = mesh_base.area_faces[near]
    n = (mesh_base.face_normals[near] * area[:, None]).sum(axis=0)
    n /= np.linalg.norm(n)
    c = (centres[near] * area[:, None]).sum(axis=0) / area.sum()
    T = _tangent_frame(c, n)
    local = transform_points(invert_T(T), centres[near])
    half = np.minimum(np.abs(local[:, :2]).max(axis=0) + 0.02, max_half_size)
    return ContactPatch(c, n, (float(half[0]), float(half[1])))


def heightfield_from_mesh(mesh_base: trimesh.Trimesh, patch: ContactPatch) -> HeightField:
    """Sample the true surface on the patch grid by ray casting along -normal.

    Args:
        mesh_base: True part surface (base frame, metres).
        patch: Where to lay the grid.

    Returns:
        The height field; its grid vertices lie on the mesh (to ray-cast precision).

    Raises:
        PhysicsError: The grid is degenerate or no ray meets the part.
    """
    center = np.asarray(patch.center_base, dtype=np.float64)
    normal = np.asarray(patch.normal_base, dtype=np.float64)
    hx, hy = patch.half_size
    if patch.cell_m <= 0 or hx <= 0 or hy <= 0:
        raise PhysicsError(
            f"contact patch half_size and cell_m must be > 0, got {patch.half_size}, {patch.cell_m}"
        )
    ncol = int(np.ceil(2 * hx / patch.cell_m)) + 1
    nrow = int(np.ceil(2 * hy / patch.cell_m)) + 1
    T0 = _tangent_frame(center, normal)
    xs = np.linspace(-hx, hx, ncol)
    ys = np.linspace(-hy, hy, nrow)
    X, Y = np.meshgrid(xs, ys)  # (nrow, ncol)
    top = float(np.max(transform_points(invert_T(T0), mesh_base.vertices)[:, 2])) + 0.01
    origins_local = np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, top)])
    origins = transform_points(T0, origins_local)
    dirs = np.broadcast_to(-T0[:3, 2], origins.shape).copy()
    # Open3D's ray caster (float32, like Embree): trimesh's own is ~40x slower here.
    rays = np.hstack([origins, dirs]).astype(np.float32)
    t_hit = (
        raycasting_scene([mesh_base]).cast_rays(o3d.core.Tensor.from_numpy(rays))["t_hit"].numpy()
    )
    ray_idx = np.nonzero(np.isfinite(t_hit))[0]
    if len(ray_idx) == 0:
        raise PhysicsError("the contact patch does not cover the part: no ray met its surface")
    depth = np.full(X.size, np.nan)
    depth[ray_idx] = t_hit[ray_idx]  # along the unit ray −z of the tangent frame [m]
    h = top - depth
    hit = np.isfinite(h)
    h[~hit] = np.nanmin(h) - HOLE_DEPTH_M
    heights = h.reshape(nrow, ncol)
    return HeightField(T0, (float(hx), float(hy)), heights, hit.reshape(nrow, ncol))


def closest_surface_points(
    mesh_base: trimesh.Trimesh, points_base: ArrayLike
) -> tuple[F64, F64, NDArray[np.int64]]:
    """Closest points on a mesh to points (N, 3), all in the mesh's frame.

    Returns:
        The closest points (N, 3) [m], their unsigned distances (N,) [m] and the ids (N,)
        of the triangles they lie on.
    """
    p = np.asarray(points_base, dtype=np.float64).reshape(-1, 3)
    closest, dist, tri = trimesh.proximity.closest_point(mesh_base, p)  # type: ignore[no-untyped-call, unused-ignore]
    return (
        np.asarray(closest, dtype=np.float64),
        np.asarray(dist, dtype=np.float64),
        np.asarray(tri, dtype=np.int64),
    )


def surface_distance(mesh_base: trimesh.Trimesh, points_base: ArrayLike) -> F64:
    """Unsigned distance (N,) [m] from points (N, 3) to the true surface."""
    return closest_surface_points(mesh_base, points_base)[1]
