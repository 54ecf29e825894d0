"""A station's true scene as exact geometry: coal bodies, distance lower bounds, containment.

:class:`TrueScene` holds the part and every obstacle of one station (the floor
included) in its base frame, as :mod:`sim.truth` tests robot bodies against them:

- Obstacles that are convex and closed (boxes, cylinders, the floor) are coal convex
  hulls with their face planes (a body inside one has a negative distance, minus the
  penetration depth); closed non-convex obstacles are triangle BVHs plus a ray-casting
  scene for a containment test; open ones, and the part (a surface), are BVHs.
- Lower bounds of the distance from balls to a body (:meth:`TrueScene.lower`): the face
  planes of a convex body; otherwise the nearest surface sample (every surface within
  reach sampled at points no farther than ``sample_m`` from any surface point, triangles
  subdivided to edges ≤ ``√3 · sample_m``) minus ``sample_m``.
- The part outside a contact patch's ball (:meth:`TrueScene.clipped_part`,
  :func:`sim.triangles.clip_outside_ball`), cached per patch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import coal
import numpy as np
import open3d as o3d
import trimesh
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from backend.core.arrays import F64

from .triangles import clip_outside_ball, closest_point_on_triangles, surface_samples
from .world import World, raycasting_scene


@dataclass(frozen=True)
class SceneBody:
    """One body of the true scene in the base frame.

    Attributes:
        name: ``"part"`` or the obstacle's name.
        geometry: coal geometry in the base frame: a convex hull (convex closed bodies)
            or a triangle BVH.
        is_part: True for the part (the contact patch applies to it).
        planes: (F, 4) outward face planes ``n·x ≤ d`` of a convex closed body: the
            largest ``n·x − d`` bounds its distance from below (and is minus the depth
            inside).
        tree: k-d tree of surface samples of any other body (see ``sample_m``).
        occupancy: Ray-casting scene for the containment test of a closed non-convex body.
    """

    name: str
    geometry: Any
    is_part: bool
    planes: F64 | None
    tree: cKDTree | None
    occupancy: Any


def triangle_bvh(tris: F64) -> Any:
    """coal triangle BVH (OBBRSS) of triangles (T, 3, 3)."""
    V = np.ascontiguousarray(tris.reshape(-1, 3), dtype=np.float64)
    F = np.arange(V.shape[0], dtype=np.int64).reshape(-1, 3)
    m = coal.BVHModelOBBRSS()
    m.beginModel(F.shape[0], V.shape[0])
    m.addVertices(V)
    m.addTriangles(F)
    m.endModel()
    return m


def coal_pose(T: F64) -> Any:
    """coal transform of a pose (4, 4)."""
    return coal.Transform3s(np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]))


def _face_planes(mesh: trimesh.Trimesh) -> F64:
    """(F, 4) distinct outward face planes ``[n, d]`` (n·x ≤ d inside) of a convex mesh."""
    n = np.asarray(mesh.face_normals, dtype=np.float64)
    d = np.einsum("ij,ij->i", n, np.asarray(mesh.triangles)[:, 0])
    planes = np.c_[n, d]
    return np.asarray(np.unique(np.round(planes, 12), axis=0))


def _scene_body(
    name: str, mesh: trimesh.Trimesh, *, is_part: bool, edge_m: float, radius_m: float
) -> SceneBody:
    """A mesh as a scene body, sampled within ``radius_m`` of the base origin (non-convex)."""
    V = np.asarray(mesh.vertices, dtype=np.float64)
    if not is_part and mesh.is_watertight and mesh.is_convex:
        pts = coal.StdVec_Vec3s()
        for v in V:
            pts.append(v)
        hull = coal.Convex.convexHull(pts, False, "")
        return SceneBody(name, hull, False, _face_planes(mesh), None, None)
    tris = np.asarray(mesh.triangles, dtype=np.float64)
    S = surface_samples(tris, edge_m, np.zeros(3), radius_m)
    tree = cKDTree(S if len(S) else np.full((1, 3), 1e6))
    occ = raycasting_scene([mesh]) if not is_part and mesh.is_watertight else None
    return SceneBody(name, triangle_bvh(tris), is_part, None, tree, occ)


class TrueScene:
    """The part and every obstacle of a station in its base frame (see the module).

    Args:
        world: The built scene.
        station: Station index.
        sample_m: Largest distance from a surface point to the nearest sample [m].
        sample_radius_m: Surfaces are sampled within this distance of the base origin
            [m]; beyond it a point is at least that minus its own distance from the
            origin away.
        query_m: Farthest distance [m] a k-d search of the samples looks.
    """

    def __init__(
        self,
        world: World,
        station: int,
        *,
        sample_m: float,
        sample_radius_m: float,
        query_m: float,
    ) -> None:
        self.sample_m = float(sample_m)
        self.sample_radius_m = float(sample_radius_m)
        self.query_m = float(query_m)
        edge = np.sqrt(3.0) * self.sample_m
        meshes = world.scene_meshes_in_base(station)
        names = ["part", *(o.name for o in world.obstacles)]
        self.bodies = [
            _scene_body(n, m, is_part=i == 0, edge_m=edge, radius_m=self.sample_radius_m)
            for i, (n, m) in enumerate(zip(names, meshes, strict=True))
        ]
        self.names = tuple(b.name for b in self.bodies)
        self._part_tris = np.asarray(meshes[0].triangles, dtype=np.float64)
        centroid = self._part_tris.mean(axis=1)
        self._part_tri_radius = float(
            np.linalg.norm(self._part_tris - centroid[:, None], axis=2).max()
        )
        self._part_tri_tree = cKDTree(centroid)
        self._clip_cache: dict[tuple[bytes, float], tuple[float, Any]] = {}
        self._req = coal.DistanceRequest()
        self._res = coal.DistanceResult()

    def lower(self, ob: SceneBody, x: F64, r: F64, limit: float) -> F64:
        """Lower bounds (K,) of the distance [m] from balls B(x, r) to one body; correct
        everywhere, tight up to ``limit`` (beyond it only "more than limit")."""
        if ob.planes is not None:
            h = ob.planes
            return np.asarray((x @ h[:, :3].T - h[:, 3]).max(axis=1) - r)
        assert ob.tree is not None
        # the k-d search stops at `bound` (far queries near a curved surface are slow);
        # a point with no sample within it is at least `bound` from every sample
        bound = min(limit, self.query_m) + float(np.max(r, initial=0.0)) + self.sample_m + 1e-3
        d, _ = ob.tree.query(x, k=1, distance_upper_bound=bound)
        d = np.minimum(d, bound)
        # surface beyond the sampled ball is at least (radius − |x|) away
        far = self.sample_radius_m - np.sqrt(np.einsum("ij,ij->i", x, x))
        return np.asarray(np.minimum(d - self.sample_m, far) - r)

    def inside_closed(self, x: F64) -> NDArray[np.bool_]:
        """(K, O) True where points (K, 3) lie inside a closed non-convex obstacle."""
        out = np.zeros((len(x), len(self.bodies)), dtype=bool)
        for j, ob in enumerate(self.bodies):
            if ob.occupancy is not None and len(x):
                t = o3d.core.Tensor.from_numpy(np.ascontiguousarray(x, dtype=np.float32))
                out[:, j] = ob.occupancy.compute_occupancy(t).numpy() > 0.5
        return out

    def clipped_part(self, w: F64, rho: float, radius: float) -> Any:
        """BVH of the part outside B(w, ρ), complete within ``radius`` of w (None: empty)."""
        key = (np.round(w, 12).tobytes(), float(rho))
        hit = self._clip_cache.get(key)
        if hit is not None and hit[0] >= radius:
            return hit[1]
        idx = self._part_tri_tree.query_ball_point(w, radius + self._part_tri_radius)
        tris = self._part_tris[np.asarray(idx, dtype=np.int64)]
        if tris.shape[0]:
            cp = closest_point_on_triangles(
                np.broadcast_to(w, (len(tris), 3)), tris[:, 0], tris[:, 1], tris[:, 2]
            )
            tris = tris[np.linalg.norm(cp - w, axis=1) <= radius]
        tris = clip_outside_ball(tris, w, rho)
        bvh = triangle_bvh(tris) if tris.shape[0] else None
        if len(self._clip_cache) >= 64:
            self._clip_cache.clear()
        self._clip_cache[key] = (float(radius), bvh)
        return bvh

    def distance(self, shape: Any, T: F64, j: int, geometry: Any = None) -> float:
        """Exact distance [m] of a coal shape posed at T (4, 4) to body j; ≤ 0 in contact.

        Args:
            shape: coal shape in its own frame.
            T: Its pose in the base frame.
            j: Body index.
            geometry: coal geometry standing for the body (the clipped part); None: the
                body's own.

        Returns:
            The distance, negated when the shape's origin lies inside a closed
            non-convex obstacle (coal's mesh distance is unsigned).
        """
        ob = self.bodies[j]
        self._res.clear()
        d = float(
            coal.distance(
                shape,
                coal_pose(T),
                ob.geometry if geometry is None else geometry,
                coal.Transform3s(),
                self._req,
                self._res,
            )
        )
        if d > 0 and ob.occupancy is not None and self.inside_closed(T[None, :3, 3])[0, j]:
            d = -d
        return d


__all__ = ["SceneBody", "TrueScene", "coal_pose", "triangle_bvh"]
