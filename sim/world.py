"""A built scene: the part and obstacles placed in the cell frame, stations, one ray caster.

The ``cell`` frame is the scene's fixed frame (z up, floor at ``floor.z``); the part
sits at ``T_cell_part`` and station k's robot base at ``T_cell_base[k]``. All
sensors share the world's Open3D ``RaycastingScene``, built once.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, NamedTuple, cast

import numpy as np
import open3d as o3d
import trimesh
from numpy.typing import NDArray

from backend.core.arrays import F64
from backend.core.transforms import invert_T, transform_points

from .errors import SceneError
from .parts import PART_KINDS, Decorations, DefectSpec, HoleSpec, MarkerSpec, Part, PatchSpec
from .parts.part import value_noise
from .scene import ObstacleModel, Scene
from .structure import DefectKind


@dataclass(frozen=True)
class Obstacle:
    """A rigid obstacle in the cell frame.

    Attributes:
        name: Scene name (``"floor"``, ``"part_support_0"`` …).
        mesh: Triangle mesh in the cell frame [m].
        albedo: Grey level in [0, 1] of its paint.
    """

    name: str
    mesh: trimesh.Trimesh
    albedo: float = 0.45


@dataclass(frozen=True)
class MarkerTruth:
    """A marker's payload and its 4 symbol corners (4, 3) in the cell frame (TL, TR, BR, BL)."""

    payload: str
    corners_cell: F64


class RayHits(NamedTuple):
    """Results of :meth:`World.cast` for N rays.

    Attributes:
        t: Distance along each (unit) ray (N,) [m]; inf for a miss.
        geometry: Index of the hit body (N,): 0 = part, 1 + i = ``obstacles[i]``, −1 = miss.
        normal_cell: Face normal (N, 3) of the hit triangle in the cell frame.
    """

    t: F64
    geometry: NDArray[np.int64]
    normal_cell: F64


def make_part(scene: Scene) -> Part:
    """The scene's part with its holes, markers, defects and paint."""
    params = scene.part_params()
    deco = Decorations(
        holes=[HoleSpec(h.at, h.radius) for h in scene.holes],
        markers=[MarkerSpec(m.payload, m.at, m.size, m.rotation, m.up) for m in scene.markers],
        defects=[
            DefectSpec(DefectKind[d.kind], d.at, d.size, d.depth, d.shape, d.rotation)
            for d in scene.defects
        ],
        specular=[PatchSpec(s.at, s.size, s.shape) for s in scene.specular],
        paint_rgb=scene.part.paint_rgb,
        speckle=scene.part.speckle,
        glossy=scene.part.glossy,
    )
    cls = PART_KINDS[scene.part.kind]
    return cls(params, deco)  # type: ignore[arg-type, call-arg]


def _obstacle_mesh(o: ObstacleModel, source_dir: str | None) -> trimesh.Trimesh:
    mesh: trimesh.Trimesh
    if o.type == "box":
        assert o.size is not None
        mesh = trimesh.creation.box(extents=o.size)
    elif o.type == "cylinder":
        assert o.radius is not None and o.height is not None
        mesh = trimesh.creation.cylinder(radius=o.radius, height=o.height, sections=48)
    else:
        assert o.path is not None
        path = Path(o.path)
        if not path.is_absolute() and source_dir is not None:
            path = Path(source_dir) / path
        try:
            loaded = trimesh.load_mesh(path, force="mesh")
        except Exception as exc:  # trimesh raises many kinds
            raise SceneError(
                f"obstacle {o.name!r}: cannot load mesh {str(path)!r}: {exc}"
            ) from None
        mesh = loaded.copy()
        cast(Any, mesh).apply_scale(o.scale)  # trimesh's apply_scale has no type hints
    mesh.apply_transform(o.pose.matrix())
    return mesh


def raycasting_scene(meshes: Sequence[trimesh.Trimesh]) -> o3d.t.geometry.RaycastingScene:
    """An Open3D ray-casting scene of triangle meshes; mesh i gets geometry id i.

    Open3D works in float32: vertices are rounded to it.
    """
    rc = o3d.t.geometry.RaycastingScene()
    for m in meshes:
        rc.add_triangles(
            o3d.core.Tensor.from_numpy(np.ascontiguousarray(m.vertices, dtype=np.float32)),
            o3d.core.Tensor.from_numpy(np.ascontiguousarray(m.faces, dtype=np.uint32)),
        )
    return rc


class World:
    """The scene built in the cell frame.

    Attributes:
        scene: The scene it was built from.
        part: The part (its own frame).
        T_cell_part: Part pose (4, 4).
        obstacles: Supports, struts, the floor … in the cell frame.
        T_cell_base: Robot base pose of every station (K, 4, 4).
        markers: Marker truth in the cell frame.
    """

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        self.part = make_part(scene)
        self.T_cell_part = scene.part.pose.matrix()
        obstacles = [Obstacle(o.name, _obstacle_mesh(o, scene.source_dir)) for o in scene.obstacles]
        for i, m in enumerate(self.part.support_meshes):
            mesh = m.copy()
            mesh.apply_transform(self.T_cell_part)
            obstacles.append(Obstacle(f"part_support_{i}", mesh, 0.3))
        if scene.floor.enabled:
            floor = trimesh.creation.box(extents=[scene.floor.size, scene.floor.size, 0.02])
            floor.apply_translation([0.0, 0.0, scene.floor.z - 0.01])
            obstacles.append(Obstacle("floor", floor, 0.55))
        self.obstacles = tuple(obstacles)
        self.T_cell_base = np.stack([s.pose.matrix() for s in scene.stations])
        self.T_cell_base = self.T_cell_part[None] @ self.T_cell_base
        self.markers = tuple(
            MarkerTruth(m.payload, transform_points(self.T_cell_part, m.corners_part))
            for m in self.part.markers
        )
        self._raycaster = self._make_raycaster(include_part=True)

    @cached_property
    def part_mesh_cell(self) -> trimesh.Trimesh:
        """The part's outer surface in the cell frame."""
        mesh = self.part.mesh.copy()
        mesh.apply_transform(self.T_cell_part)
        return mesh

    def _make_raycaster(self, *, include_part: bool) -> o3d.t.geometry.RaycastingScene:
        part = self.part_mesh_cell
        if not include_part:
            # Keep ids aligned: a degenerate far-away triangle stands in for the part.
            part = trimesh.Trimesh(
                [[1e6, 1e6, 1e6], [1e6, 1e6 + 1e-3, 1e6], [1e6, 1e6, 1e6 + 1e-3]], [[0, 1, 2]]
            )
        return raycasting_scene([part] + [o.mesh for o in self.obstacles])

    @cached_property
    def _empty_raycaster(self) -> o3d.t.geometry.RaycastingScene:
        return self._make_raycaster(include_part=False)

    def cast(
        self,
        origins_cell: NDArray[np.floating],
        dirs_cell: NDArray[np.floating],
        *,
        include_part: bool = True,
    ) -> RayHits:
        """Cast N rays (unit directions) in the cell frame.

        Args:
            origins_cell: Ray origins (N, 3) [m].
            dirs_cell: Unit directions (N, 3).
            include_part: False renders the empty cell (the locate stage's calibration image).
        """
        rays = np.concatenate([origins_cell, dirs_cell], axis=1).astype(np.float32)
        rc = self._raycaster if include_part else self._empty_raycaster
        ans = rc.cast_rays(o3d.core.Tensor.from_numpy(rays), nthreads=0)
        t = ans["t_hit"].numpy().astype(np.float64)
        gid = ans["geometry_ids"].numpy().astype(np.int64)
        miss = ~np.isfinite(t)
        gid[miss] = -1
        normals = ans["primitive_normals"].numpy().astype(np.float64)
        return RayHits(t, gid, normals)

    def ray_batch(self, n: int) -> RayBatch:
        """A reusable batch of ``n`` rays against the whole cell (see :class:`RayBatch`)."""
        return RayBatch(self._raycaster, n)

    def surface_properties(
        self, points_cell: F64, geometry: NDArray[np.int64]
    ) -> tuple[F64, NDArray[np.bool_]]:
        """Diffuse colour (N, 3) in [0, 1] and glossiness (N,) of hit points (N, 3).

        Args:
            points_cell: Hit points in the cell frame [m].
            geometry: Body index of each hit (see :class:`RayHits`).
        """
        albedo = np.zeros((len(points_cell), 3))
        specular = np.zeros(len(points_cell), dtype=bool)
        on_part = geometry == 0
        if np.any(on_part):
            p_part = self.to_part(points_cell[on_part])
            albedo[on_part] = self.part.albedo_at(p_part)
            specular[on_part] = self.part.specular_at(p_part)
        for i, o in enumerate(self.obstacles):
            sel = geometry == i + 1
            if np.any(sel):
                grey = o.albedo * (1.0 + 0.15 * value_noise(points_cell[sel], 0.03, seed=i + 11))
                albedo[sel] = grey[:, None]
        return np.clip(albedo, 0.0, 1.0), specular

    def to_part(self, points_cell: F64) -> F64:
        """Points (N, 3) from the cell frame to the part frame."""
        return affine(invert_T(self.T_cell_part), points_cell)

    def T_base_cell(self, station: int) -> F64:
        """The cell frame (4, 4) seen from station ``station``'s base."""
        return invert_T(self.T_cell_base[station])

    def part_mesh_in_base(self, station: int) -> trimesh.Trimesh:
        """The true part surface in station ``station``'s base frame."""
        mesh = self.part_mesh_cell.copy()
        mesh.apply_transform(self.T_base_cell(station))
        return mesh

    def scene_meshes_in_base(self, station: int) -> list[trimesh.Trimesh]:
        """The part, then every obstacle (the floor included), in station ``station``'s
        base frame."""
        T = self.T_base_cell(station)
        meshes = [self.part_mesh_in_base(station)]
        for o in self.obstacles:
            m = o.mesh.copy()
            m.apply_transform(T)
            meshes.append(m)
        return meshes

    def markers_in_base(self, station: int) -> list[MarkerTruth]:
        """Marker corners in station ``station``'s base frame."""
        T = self.T_base_cell(station)
        return [MarkerTruth(m.payload, transform_points(T, m.corners_cell)) for m in self.markers]


def affine(T: F64, points: F64) -> F64:
    """``T`` (4, 4) applied to points (N, 3) column by column.

    Same result as ``transform_points``; avoids a BLAS call whose threads thrash when a
    megapixel of points meets a busy machine.
    """
    p = np.asarray(points)
    out = np.empty((len(p), 3))
    for i in range(3):
        out[:, i] = T[i, 0] * p[:, 0] + T[i, 1] * p[:, 1] + T[i, 2] * p[:, 2] + T[i, 3]
    return out


def build_world(scene: Scene) -> World:
    """Place the scene's part, obstacles and stations in the cell and build the ray caster."""
    return World(scene)


class RayBatch:
    """``n`` rays cast again and again on preallocated buffers (a sensor's read loop).

    :meth:`World.cast` allocates its input tensor and converts every output; a laser read
    each control period only needs the hit distances of a few rays, so this keeps one
    float32 ray buffer shared with its Open3D tensor and returns ``t_hit`` alone.

    Args:
        raycaster: The scene to cast against.
        n: Number of rays per cast.
    """

    def __init__(self, raycaster: o3d.t.geometry.RaycastingScene, n: int) -> None:
        self._rc = raycaster
        self._rays = np.zeros((n, 6), dtype=np.float32)
        self._tensor = o3d.core.Tensor.from_numpy(self._rays)  # shares the buffer

    def distances(self, origins_cell: F64, dirs_cell: F64) -> F64:
        """Hit distances (n,) [m] along unit directions (n, 3) from origins (n, 3); inf on a miss."""
        self._rays[:, :3] = origins_cell
        self._rays[:, 3:] = dirs_cell
        t: F64 = self._rc.cast_rays(self._tensor)["t_hit"].numpy().astype(np.float64)
        return t
