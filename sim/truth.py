"""Exact collision checks of robot + tool configurations against the true scene.

The ground truth for tests, benchmarks and the planning suite: the planner's collision
bodies (:func:`backend.planning.geometry.primitives`: arm capsules and tool boxes, the
probe's contact face excluded) against the simulator's own geometry of a station — the
part's surface, every obstacle and the floor (:class:`sim.world.World`) — in the
station's base frame, with coal (the exact GJK/EPA distance of a capsule or box to a
triangle BVH or a convex hull).

Rules:

- The part is a surface (its meshes are open): a body touches it or not; there is no
  inside. Obstacles that are convex and closed (boxes, cylinders, the floor) are convex
  hulls, so a body inside one has a negative distance (penetration depth); closed
  non-convex obstacles are BVHs plus a containment test of the body's centre; open
  ones are surfaces.
- The base link is left out of the environment test (it stands on its pedestal);
  self-collision is tested between bodies at least three links apart, base included.
- **Contact patch.** With ``patch_centers`` the tool bodies ignore the part's surface
  inside the ball of ``patch_radius_m`` about the contact point (the planner ignores
  the capture's cloud there). The surface they are tested against is the part's
  triangles outside that ball, and the triangles that cross its sphere cut by longest-edge
  bisection down to edges ≤ ``PATCH_EDGE_M`` (1 mm): pieces inside the ball are
  dropped, pieces outside kept, pieces still crossing kept whole. So the tested
  surface holds all of the part outside the ball plus a fringe of at most 1 mm inside
  it; no surface outside the ball is ignored. Arm bodies and obstacles never have a
  patch.

Speed: a conservative pre-filter clears what is certainly far from everything and only
the rest goes to coal. Every surface within reach of the robot is sampled at points no
farther than ``sample_m`` from any surface point (triangles subdivided to edges ≤
``√3 · sample_m``); the distance from x to the nearest sample minus ``sample_m`` bounds
the distance from x to the surface from below. A body whose bounding sphere, or else
every sphere of its cover (:func:`backend.planning.geometry.build_sphere_model`), is
farther than its radius plus the margin from every surface, and whose centre is not
inside a closed obstacle, is clear; the others get the exact distance.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal, NamedTuple

import coal
import numpy as np
import open3d as o3d
import trimesh
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from backend.planning.geometry import (
    FLANGE,
    Primitive,
    ball_outside_ball,
    build_sphere_model,
    frame_poses,
    segment_distance,
    transform_local,
)
from backend.robot import UR10E, load_tool_calibration

from .errors import SimError
from .world import World

F64 = NDArray[np.float64]
Bool = NDArray[np.bool_]
PATCH_EDGE_M = 0.001
"""Edge length [m] down to which part triangles crossing a contact patch's sphere are cut."""


class PathCheck(NamedTuple):
    """Exact check of a joint-space polyline sampled at a joint resolution.

    Attributes:
        segment_collides: (M − 1,) True where a sampled state of segment i collides.
        states: (K, 6) the sampled configurations [rad], both ends of every segment.
        segment: (K,) index of the segment each state belongs to.
        collides: (K,) True where a state collides.
        first: Index into ``states`` of the first colliding state, −1 if none.
    """

    segment_collides: Bool
    states: F64
    segment: NDArray[np.int64]
    collides: Bool
    first: int


def closest_point_on_triangles(p: F64, a: F64, b: F64, c: F64) -> F64:
    """Closest points (N, 3) of triangles a b c (each (N, 3)) to points p (N, 3).

    Ericson, Real-Time Collision Detection 5.1.5 (Voronoi regions of the vertices and
    edges, else the face), vectorised.
    """
    ab, ac, ap = b - a, c - a, p - a
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3 = np.einsum("ij,ij->i", ab, bp)
    d4 = np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5 = np.einsum("ij,ij->i", ab, cp)
    d6 = np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    den = np.where(np.abs(va + vb + vc) > 1e-300, va + vb + vc, 1e-300)
    v = vb / den
    w = vc / den
    out = a + v[:, None] * ab + w[:, None] * ac  # inside the face
    with np.errstate(divide="ignore", invalid="ignore"):
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        t_ac = d2 / (d2 - d6)
        t_ab = d1 / (d1 - d3)
    regions = [
        ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), b + np.nan_to_num(t_bc)[:, None] * (c - b)),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + np.nan_to_num(t_ac)[:, None] * ac),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + np.nan_to_num(t_ab)[:, None] * ab),
        ((d6 >= 0) & (d5 <= d6), c),
        ((d3 >= 0) & (d4 <= d3), b),
        ((d1 <= 0) & (d2 <= 0), a),
    ]
    for sel, q in regions:  # later ones take precedence, as in Ericson's early returns
        out = np.where(sel[:, None], q, out)
    return np.asarray(out)


def _bisect(tris: F64) -> F64:
    """(2T, 3, 3) triangles (T, 3, 3) split at the midpoint of their longest edge.

    Repeated, this keeps the pieces' shape bounded (a long sliver is cut across, not
    into ever thinner slivers).
    """
    e = tris - np.roll(tris, 1, axis=1)  # edge k runs from corner k-1 to corner k
    i = np.argmax(np.einsum("tki,tki->tk", e, e), axis=1)
    n = np.arange(tris.shape[0])
    a, b, c = tris[n, (i - 1) % 3], tris[n, i], tris[n, (i + 1) % 3]
    mid = 0.5 * (a + b)
    return np.concatenate([np.stack([a, mid, c], 1), np.stack([mid, b, c], 1)])


def _longest_edge(tris: F64) -> F64:
    e = tris - np.roll(tris, 1, axis=1)
    return np.asarray(np.sqrt(np.einsum("tki,tki->tk", e, e)).max(axis=1))


def surface_samples(tris: F64, edge_m: float, centre: F64, radius: float) -> F64:
    """Vertices (M, 3) of triangles (T, 3, 3) subdivided to edges ≤ ``edge_m`` [m].

    Every point of the triangles within ``radius`` of ``centre`` is within
    ``edge_m / √3`` of a returned vertex (a triangle with edges ≤ e has every point
    within e/√3 of a corner); triangles entirely farther are dropped on the way.
    """
    out: list[F64] = []
    t = np.asarray(tris, dtype=np.float64).reshape(-1, 3, 3)
    while t.shape[0]:
        m = t.mean(axis=1)
        reach = np.sqrt(np.einsum("tki,tki->tk", t - m[:, None], t - m[:, None])).max(axis=1)
        t = t[np.linalg.norm(m - centre, axis=1) - reach <= radius]
        small = _longest_edge(t) <= edge_m
        out.append(t[small].reshape(-1, 3))
        t = _bisect(t[~small])
    P = np.concatenate(out) if out else np.zeros((0, 3))
    return np.asarray(np.unique(np.round(P, 9), axis=0))


def clip_outside_ball(tris: F64, w: F64, rho: float, edge_m: float = PATCH_EDGE_M) -> F64:
    """Triangles (K, 3, 3) covering the surface of ``tris`` (T, 3, 3) outside B(w, ρ).

    Triangles inside the ball are dropped, those outside kept; those crossing its sphere
    are cut in halves until their edges are ≤ ``edge_m`` and the pieces still crossing are
    kept whole (a fringe of at most ``edge_m`` inside the ball).
    """
    keep: list[F64] = []
    t = np.asarray(tris, dtype=np.float64).reshape(-1, 3, 3)
    while t.shape[0]:
        n = t.shape[0]
        inside = np.all(np.linalg.norm(t - w, axis=2) <= rho, axis=1)
        near = (
            np.linalg.norm(
                closest_point_on_triangles(np.broadcast_to(w, (n, 3)), t[:, 0], t[:, 1], t[:, 2])
                - w,
                axis=1,
            )
            < rho
        )
        cross = near & ~inside
        done = ~near | (cross & (_longest_edge(t) <= edge_m))
        keep.append(t[done])
        t = _bisect(t[cross & ~done])
    return np.concatenate(keep) if keep else np.zeros((0, 3, 3))


def _bvh(tris: F64) -> Any:
    """coal triangle BVH (OBBRSS) of triangles (T, 3, 3)."""
    V = np.ascontiguousarray(tris.reshape(-1, 3), dtype=np.float64)
    F = np.arange(V.shape[0], dtype=np.int64).reshape(-1, 3)
    m = coal.BVHModelOBBRSS()
    m.beginModel(F.shape[0], V.shape[0])
    m.addVertices(V)
    m.addTriangles(F)
    m.endModel()
    return m


class _Pieces(NamedTuple):
    """Spheres of the pre-filter, grouped by body.

    Attributes:
        frame: (S,) frame index of each sphere.
        local: (S, 3) centre in its frame [m].
        radius: (S,) radius [m].
        inner: (S,) radius of the ball about the centre inside the body [m].
        col: (S,) index into the environment bodies, non-decreasing.
        start: (E,) first sphere of each environment body.
    """

    frame: NDArray[np.int64]
    local: F64
    radius: F64
    inner: F64
    col: NDArray[np.int64]
    start: NDArray[np.int64]


@dataclass(frozen=True)
class _EnvObject:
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


def _face_planes(mesh: trimesh.Trimesh) -> F64:
    """(F, 4) distinct outward face planes ``[n, d]`` (n·x ≤ d inside) of a convex mesh."""
    n = np.asarray(mesh.face_normals, dtype=np.float64)
    d = np.einsum("ij,ij->i", n, np.asarray(mesh.triangles)[:, 0])
    planes = np.c_[n, d]
    return np.asarray(np.unique(np.round(planes, 12), axis=0))


def _env_object(
    name: str, mesh: trimesh.Trimesh, *, is_part: bool, edge_m: float, radius_m: float
) -> _EnvObject:
    V = np.asarray(mesh.vertices, dtype=np.float64)
    if not is_part and mesh.is_watertight and mesh.is_convex:
        pts = coal.StdVec_Vec3s()
        for v in V:
            pts.append(v)
        hull = coal.Convex.convexHull(pts, False, "")
        return _EnvObject(name, hull, False, _face_planes(mesh), None, None)
    tris = np.asarray(mesh.triangles, dtype=np.float64)
    S = surface_samples(tris, edge_m, np.zeros(3), radius_m)
    tree = cKDTree(S if len(S) else np.full((1, 3), 1e6))
    occ = None
    if not is_part and mesh.is_watertight:
        occ = o3d.t.geometry.RaycastingScene()
        occ.add_triangles(
            o3d.core.Tensor.from_numpy(np.ascontiguousarray(V, dtype=np.float32)),
            o3d.core.Tensor.from_numpy(np.ascontiguousarray(mesh.faces, dtype=np.uint32)),
        )
    return _EnvObject(name, _bvh(tris), is_part, None, tree, occ)


def _coal_shape(p: Primitive) -> Any:
    if p.kind == "capsule":
        return coal.Capsule(p.radius, 2.0 * p.half_length)
    return coal.Box(*(2.0 * p.half_extents))


def _transform(T: F64) -> Any:
    return coal.Transform3s(np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]))


class TruthChecker:
    """Exact collision checks of robot + tool against a station's true scene.

    Args:
        world: The built scene.
        station: Station index; configurations are in its base frame.
        tool: Tool calibration name.
        sample_m: Largest distance from a surface point to the nearest pre-filter
            sample [m] (non-convex bodies: the part, mesh obstacles).
        max_margin_m: Largest margin the pre-filter is built for [m].
    """

    def __init__(
        self,
        world: World,
        station: int,
        *,
        tool: str = "cw_probe",
        sample_m: float = 0.005,
        max_margin_m: float = 0.1,
    ) -> None:
        if not 0 <= station < len(world.scene.stations):
            raise SimError(
                f"station {station} does not exist: the scene has "
                f"{len(world.scene.stations)} (0–{len(world.scene.stations) - 1})",
                field="station",
            )
        self.world = world
        self.station = int(station)
        self.tool = load_tool_calibration(tool)
        self.robot = UR10E
        self.model = build_sphere_model(self.tool, UR10E)
        m = self.model
        prims = m.primitives
        self.body_names = m.names
        self.sample_m = float(sample_m)
        self.max_margin_m = float(max_margin_m)
        self.query_m = 0.1
        """Farthest distance [m] a k-d search of the pre-filter looks."""
        # Every point of every body lies within `reach_m` of the base origin: per frame
        # the joints' translations up to it plus its farthest cover sphere.
        hyp = np.hypot(UR10E.d, UR10E.a)
        to_frame = np.r_[
            0.0, [hyp[: f - 1].sum() + abs(UR10E.d[f - 1]) for f in range(1, 7)], hyp.sum()
        ]
        self.reach_m = float(
            np.max(to_frame[m.frame] + np.linalg.norm(m.center_local, axis=1) + m.radius)
        )
        self._sample_radius = self.reach_m + self.max_margin_m + 0.05
        edge = np.sqrt(3.0) * self.sample_m
        T = world.T_base_cell(station)
        part = world.part_mesh_in_base(station)
        objs = [_env_object("part", part, is_part=True, edge_m=edge, radius_m=self._sample_radius)]
        for o in world.obstacles:
            mesh = o.mesh.copy()
            mesh.apply_transform(T)
            objs.append(
                _env_object(o.name, mesh, is_part=False, edge_m=edge, radius_m=self._sample_radius)
            )
        self._objects = objs
        self.object_names = tuple(o.name for o in objs)
        self._part_tris = np.asarray(part.triangles, dtype=np.float64)
        centroid = self._part_tris.mean(axis=1)
        self._part_tri_radius = float(
            np.linalg.norm(self._part_tris - centroid[:, None], axis=2).max()
        )
        self._part_tri_tree = cKDTree(centroid)
        self._shapes = [_coal_shape(p) for p in prims]
        self._T_prim = np.stack([p.T_frame_prim for p in prims])
        self._T_prim_inv = np.linalg.inv(self._T_prim)
        self._frame = np.array([p.frame for p in prims])
        self._tool = np.array([p.is_tool for p in prims])
        self._env_bodies = np.nonzero(self._frame != 0)[0]
        self._inner = np.array(
            [p.radius if p.kind == "capsule" else float(np.min(p.half_extents)) for p in prims]
        )
        # Pre-filter pieces per environment body, in body order: a capsule's cover spheres,
        # a box's bounding sphere; with a contact patch a tool box's fine cover (if it has
        # one) stands for it against the part.
        self._pieces = self._make_pieces(patched=False)
        self._patch_pieces = self._make_pieces(patched=True)
        self._clip_cache: dict[tuple[bytes, float], tuple[float, Any]] = {}
        self._req = coal.DistanceRequest()
        self._res = coal.DistanceResult()
        self.stats = {"configs": 0, "exact_env": 0, "exact_self": 0}

    # -- poses --------------------------------------------------------------------------
    def _prim_poses(self, q: F64) -> F64:
        """(N, P, 4, 4) base-frame poses of every body."""
        F = frame_poses(q, self.robot)
        return np.asarray(F[:, self._frame] @ self._T_prim[None])

    # -- lower bounds ---------------------------------------------------------------------
    def _lower(self, ob: _EnvObject, x: F64, r: F64, limit: float) -> F64:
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
        far = self._sample_radius - np.sqrt(np.einsum("ij,ij->i", x, x))
        return np.asarray(np.minimum(d - self.sample_m, far) - r)

    def _make_pieces(self, *, patched: bool) -> _Pieces:
        m = self.model
        frame, local, radius, inner, col = [], [], [], [], []
        for c, k in enumerate(self._env_bodies):
            p = m.primitives[k]
            fine = np.nonzero((m.prim == k) & m.contact)[0]
            if p.kind == "capsule" or (patched and p.is_tool and fine.size):
                s = np.nonzero((m.prim == k) & ~m.contact)[0] if p.kind == "capsule" else fine
                frame.append(m.frame[s])
                local.append(m.center_local[s])
                radius.append(m.radius[s])
                inner.append(m.inner_radius[s])
                col.append(np.full(s.size, c))
            else:
                frame.append(np.array([p.frame]))
                local.append(m.bound_center[k][None])
                radius.append(np.array([m.bound_radius[k]]))
                inner.append(np.array([self._inner[k]]))
                col.append(np.array([c]))
        cols = np.concatenate(col)
        return _Pieces(
            np.concatenate(frame),
            np.concatenate(local),
            np.concatenate(radius),
            np.concatenate(inner),
            cols,
            np.r_[0, np.nonzero(np.diff(cols))[0] + 1],
        )

    def _piece_bounds(
        self, F: F64, pc: F64 | None, rho: float, limit: float, thresholds: tuple[float, ...]
    ) -> tuple[F64, F64]:
        """Bounds of every environment body's distance to every scene body.

        Args:
            F: (N, 8, 4, 4) frame poses.
            pc: (N, 3) contact patch centres or None.
            rho: Patch radius [m].
            limit: The bounds are tight up to this distance [m].
            thresholds: Distances [m] at which the tool's bounds against the part outside
                the patch are tested (the bound is the largest one passed).

        Returns:
            ``(lower (N, E, O), upper (N, E))``: lower bounds per scene body, and an upper
            bound of the body's distance to the scene (∞ where none is known), both [m].
        """
        n = F.shape[0]
        n_body, n_obj = self._env_bodies.size, len(self._objects)
        lb = np.empty((n, n_body, n_obj))
        ub = np.full((n, n_body), np.inf)
        for j, ob in enumerate(self._objects):
            pieces = self._patch_pieces if ob.is_part and pc is not None else self._pieces
            X = transform_local(F, pieces.frame, pieces.local)
            x = X.reshape(-1, 3)
            r = np.tile(pieces.radius, n)
            if ob.is_part and pc is not None:
                tool = np.tile(self._tool[self._env_bodies][pieces.col], n)
                w = np.repeat(pc, pieces.radius.size, axis=0)
                low = self._lower(ob, x, r, limit)  # the whole part: a bound for all
                # a tool piece is farther than t from the part outside the patch ball if
                # its ball grown by t holds no part surface outside the patch ball
                xt, rt, wt = x[tool], r[tool], w[tool]
                lt = low[tool]
                for t in thresholds:
                    cc, rr, empty = ball_outside_ball(xt, rt + t, wt, rho)
                    clear = empty | (self._lower(ob, cc, rr, 0.0) > 0)
                    lt = np.where(clear, np.maximum(lt, t + 1e-9), lt)
                low[tool] = lt
            else:
                tool = np.zeros(x.shape[0], dtype=bool)
                low = self._lower(ob, x, r, limit)
            lb[:, :, j] = np.minimum.reduceat(low.reshape(n, -1), pieces.start, axis=1)
            if ob.tree is not None:
                # the nearest sample (a surface point) from a piece's centre minus the ball
                # about it inside the body
                bound = min(limit, self.query_m) + float(pieces.radius.max())
                d, _ = ob.tree.query(x, k=1, distance_upper_bound=bound)
                u = d - np.tile(pieces.inner, n)
                u[tool] = np.inf
                ub = np.minimum(ub, np.minimum.reduceat(u.reshape(n, -1), pieces.start, axis=1))
        return lb, ub

    def _inside_closed(self, x: F64) -> NDArray[np.bool_]:
        """(K, O) True where points (K, 3) lie inside a closed non-convex obstacle."""
        out = np.zeros((len(x), len(self._objects)), dtype=bool)
        for j, ob in enumerate(self._objects):
            if ob.occupancy is not None and len(x):
                t = o3d.core.Tensor.from_numpy(np.ascontiguousarray(x, dtype=np.float32))
                out[:, j] = ob.occupancy.compute_occupancy(t).numpy() > 0.5
        return out

    # -- exact --------------------------------------------------------------------------
    def _clipped_part(self, w: F64, rho: float, radius: float) -> Any:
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
        bvh = _bvh(tris) if tris.shape[0] else None
        if len(self._clip_cache) >= 64:
            self._clip_cache.clear()
        self._clip_cache[key] = (float(radius), bvh)
        return bvh

    def _exact(self, Tk: F64, k: int, j: int, cap: float, w: F64 | None, rho: float) -> float:
        """Exact distance [m] of body k posed at Tk (4, 4) to scene body j; ≤ 0 in contact.

        With a patch centre w the tool bodies see the part outside B(w, ρ), complete
        within ``cap`` of the body (a larger result only means "more than cap").
        """
        self.stats["exact_env"] += 1
        ob = self._objects[j]
        geometry = ob.geometry
        if ob.is_part and w is not None and bool(self._tool[k]):
            lim = cap if np.isfinite(cap) else 1e3
            R = float(self.model.bound_radius[k])
            geometry = self._clipped_part(w, rho, float(np.linalg.norm(Tk[:3, 3] - w)) + R + lim)
            if geometry is None:
                return float("inf")
        self._res.clear()
        d = float(
            coal.distance(
                self._shapes[k], _transform(Tk), geometry, coal.Transform3s(), self._req, self._res
            )
        )
        if d > 0 and ob.occupancy is not None and self._inside_closed(Tk[None, :3, 3])[0, j]:
            d = -d
        return d

    # -- public -------------------------------------------------------------------------
    def env_clearance(
        self,
        q: ArrayLike,
        *,
        patch_centers: ArrayLike | None = None,
        patch_radius_m: float = 0.035,
    ) -> F64:
        """Smallest exact distance [m] of any body to the scene, per configuration.

        Args:
            q: (N, 6) configurations [rad] in the station's base frame.
            patch_centers: (N, 3) contact points [m]: tool bodies ignore the part's surface
                within ``patch_radius_m`` of them (see the module's rules).
            patch_radius_m: Radius of the ignored contact patch [m].

        Returns:
            (N,) clearance [m] of the nearest body (the base link excepted); ≤ 0 in
            contact (minus the penetration depth inside a convex obstacle).
        """
        Q, patch = self._inputs(q, patch_centers)
        rho = float(patch_radius_m)
        out = np.empty(len(Q))
        eb = self._env_bodies
        n_obj = len(self._objects)
        for s in range(0, len(Q), 1024):
            F = frame_poses(Q[s : s + 1024], self.robot)
            P = np.asarray(F[:, self._frame] @ self._T_prim[None])
            pc = None if patch is None else patch[s : s + 1024]
            lb, ub = self._piece_bounds(F, pc, rho, self.query_m, (0.005, 0.01, 0.02, 0.05, 0.1))
            x = P[:, eb][:, :, :3, 3].reshape(-1, 3)
            lb[self._inside_closed(x).reshape(lb.shape)] = -np.inf
            flat = lb.reshape(lb.shape[0], -1)
            for i in range(P.shape[0]):
                best = float(ub[i].min())
                w = None if pc is None else pc[i]
                for f in np.argsort(flat[i]):
                    if flat[i, f] > best or flat[i, f] == np.inf:
                        break
                    k, j = int(eb[f // n_obj]), int(f % n_obj)
                    best = min(best, self._exact(P[i, k], k, j, best, w, rho))
                out[s + i] = best
        self.stats["configs"] += len(Q)
        return out

    def env_collides(
        self,
        q: ArrayLike,
        *,
        margin_m: float = 0.0,
        patch_centers: ArrayLike | None = None,
        patch_radius_m: float = 0.035,
    ) -> Bool:
        """(N,) True where a body (the base link excepted) is within ``margin_m`` of the
        scene, i.e. ``env_clearance ≤ margin_m``, settled by the pre-filter where it can."""
        Q, patch = self._inputs(q, patch_centers)
        margin = float(margin_m)
        if not 0 <= margin <= self.max_margin_m:
            raise SimError(
                f"margin_m must be in [0, {self.max_margin_m}] m, got {margin}", field="margin_m"
            )
        rho = float(patch_radius_m)
        eb = self._env_bodies
        out = np.zeros(len(Q), dtype=bool)
        for s in range(0, len(Q), 1024):
            F = frame_poses(Q[s : s + 1024], self.robot)
            P = np.asarray(F[:, self._frame] @ self._T_prim[None])
            pc = None if patch is None else patch[s : s + 1024]
            lb, _ = self._piece_bounds(F, pc, rho, margin, (margin,))
            inside = self._inside_closed(P[:, eb][:, :, :3, 3].reshape(-1, 3)).reshape(lb.shape)
            hit: Bool = np.asarray(inside.any(axis=(1, 2)))
            doubt = lb <= margin
            for i in np.nonzero(doubt.any(axis=(1, 2)) & ~hit)[0]:
                w = None if pc is None else pc[i]
                cs, js = np.nonzero(doubt[i])
                order = np.argsort(lb[i, cs, js])
                for c, j in zip(cs[order], js[order], strict=True):
                    k = int(eb[c])
                    if self._exact(P[i, k], k, int(j), margin, w, rho) <= margin:
                        hit[i] = True
                        break
            out[s : s + len(P)] = hit
        self.stats["configs"] += len(Q)
        return out

    def self_collides(self, q: ArrayLike, *, margin_m: float = 0.0) -> Bool:
        """(N,) True where two bodies at least three links apart are within ``margin_m``.

        Capsule pairs by the exact segment distance, capsule–box pairs by coal after a
        bounding-sphere test.
        """
        Q, _ = self._inputs(q, None)
        m = self.model
        prims = m.primitives
        sm = float(margin_m)
        A, B = m.self_pairs[:, 0], m.self_pairs[:, 1]
        out = np.zeros(len(Q), dtype=bool)
        for s in range(0, len(Q), 1024):
            P = self._prim_poses(Q[s : s + 1024])
            c = P[:, :, :3, 3]
            near = (
                np.linalg.norm(c[:, A] - c[:, B], axis=-1)
                <= m.bound_radius[A] + m.bound_radius[B] + sm
            )
            hit = np.zeros(len(P), dtype=bool)
            for p in np.nonzero(near.any(axis=0))[0]:
                a, b = int(A[p]), int(B[p])
                rows = np.nonzero(near[:, p] & ~hit)[0]
                if rows.size == 0:
                    continue
                pa, pb = prims[a], prims[b]
                if pa.kind == "capsule" and pb.kind == "capsule":
                    ea = _segment_ends(P[rows, a], pa.half_length)
                    eb = _segment_ends(P[rows, b], pb.half_length)
                    d = segment_distance(ea[0], ea[1], eb[0], eb[1]) - pa.radius - pb.radius
                    hit[rows[d <= sm]] = True
                    continue
                for i in rows:
                    self.stats["exact_self"] += 1
                    self._res.clear()
                    d = coal.distance(
                        self._shapes[a],
                        _transform(P[i, a]),
                        self._shapes[b],
                        _transform(P[i, b]),
                        self._req,
                        self._res,
                    )
                    if d <= sm:
                        hit[i] = True
            out[s : s + len(P)] = hit
        return out

    def collides(
        self,
        q: ArrayLike,
        *,
        margin_m: float = 0.0,
        patch_centers: ArrayLike | None = None,
        patch_radius_m: float = 0.035,
        self_margin_m: float | None = None,
    ) -> Bool:
        """(N,) True where a configuration is within ``margin_m`` of the scene or of itself.

        Args:
            q: (N, 6) configurations [rad].
            margin_m: Smallest allowed clearance to the scene [m].
            patch_centers: (N, 3) contact points (see :meth:`env_clearance`).
            patch_radius_m: Radius of the contact patch [m].
            self_margin_m: Smallest allowed distance between bodies [m]; default
                ``margin_m``.
        """
        env = self.env_collides(
            q, margin_m=margin_m, patch_centers=patch_centers, patch_radius_m=patch_radius_m
        )
        sm = margin_m if self_margin_m is None else self_margin_m
        return env | self.self_collides(q, margin_m=sm)

    def path_collisions(
        self,
        path: ArrayLike,
        *,
        resolution_rad: float = 0.01,
        margin_m: float = 0.0,
        patch_centers: ArrayLike | Literal["tcp"] | None = None,
        patch_radius_m: float = 0.035,
        self_margin_m: float | None = None,
    ) -> PathCheck:
        """Exact check of a joint-space polyline at ``resolution_rad`` per joint.

        Args:
            path: (M, 6) configurations [rad]; each segment is sampled so that no joint
                moves more than ``resolution_rad`` between states (ends included).
            resolution_rad: Largest joint step between sampled states [rad].
            margin_m: See :meth:`collides`.
            patch_centers: None; (M, 3) contact points at the path's vertices
                (interpolated linearly along each segment); or ``"tcp"``: every sampled
                state's own tcp (a probe sliding on the part).
            patch_radius_m: Radius of the contact patch [m].
            self_margin_m: See :meth:`collides`.
        """
        Q = np.asarray(path, dtype=np.float64).reshape(-1, 6)
        if Q.shape[0] < 2 or resolution_rad <= 0:
            raise SimError(
                "a path needs at least 2 configurations and resolution_rad > 0", field="path"
            )
        steps = np.maximum(
            np.ceil(np.abs(np.diff(Q, axis=0)).max(axis=1) / resolution_rad).astype(np.int64), 1
        )
        seg = np.repeat(np.arange(len(steps)), steps + 1)
        t = np.concatenate([np.linspace(0.0, 1.0, k + 1) for k in steps])
        S = Q[seg] + t[:, None] * (Q[seg + 1] - Q[seg])
        patch: F64 | None = None
        if isinstance(patch_centers, str):
            if patch_centers != "tcp":
                raise SimError(
                    f"patch_centers must be None, (M, 3) points or 'tcp', got {patch_centers!r}",
                    field="patch_centers",
                )
            F = frame_poses(S, self.robot)[:, FLANGE] @ self.tool.T_flange_tcp
            patch = F[:, :3, 3]
        elif patch_centers is not None:
            W = np.asarray(patch_centers, dtype=np.float64).reshape(-1, 3)
            if W.shape[0] != Q.shape[0]:
                raise SimError(
                    f"patch_centers needs one point per path vertex ({Q.shape[0]}), got "
                    f"{W.shape[0]}",
                    field="patch_centers",
                )
            patch = W[seg] + t[:, None] * (W[seg + 1] - W[seg])
        hit = self.collides(
            S,
            margin_m=margin_m,
            patch_centers=patch,
            patch_radius_m=patch_radius_m,
            self_margin_m=self_margin_m,
        )
        seg_hit: Bool = np.zeros(len(steps), dtype=bool)
        np.logical_or.at(seg_hit, seg, hit)
        first = int(np.argmax(hit)) if hit.any() else -1
        return PathCheck(seg_hit, S, seg, hit, first)

    def _inputs(self, q: ArrayLike, patch_centers: ArrayLike | None) -> tuple[F64, F64 | None]:
        Q = np.asarray(q, dtype=np.float64).reshape(-1, 6)
        if not np.all(np.isfinite(Q)):
            raise SimError("configurations must be finite", field="q")
        if patch_centers is None:
            return Q, None
        W = np.asarray(patch_centers, dtype=np.float64).reshape(-1, 3)
        if W.shape[0] != Q.shape[0]:
            raise SimError(
                f"patch_centers must be (N, 3) with N = {Q.shape[0]} configurations, got "
                f"{W.shape[0]} points",
                field="patch_centers",
            )
        return Q, W


def _segment_ends(T: F64, half_length: float) -> tuple[F64, F64]:
    """End points (K, 3) of capsule segments posed by T (K, 4, 4) (segment along z)."""
    return T[:, :3, 3] - half_length * T[:, :3, 2], T[:, :3, 3] + half_length * T[:, :3, 2]
