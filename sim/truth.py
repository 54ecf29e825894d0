"""Exact collision checks of robot + tool configurations against the true scene.

The ground truth for tests, benchmarks and the planning suite: the planner's collision
bodies (:func:`backend.planning.geometry.primitives`: arm capsules and tool boxes, the
probe's contact face excluded) against the simulator's own geometry of a station — the
part's surface, every obstacle and the floor (:class:`sim.truth_scene.TrueScene`) — in
the station's base frame, with coal (the exact GJK/EPA distance of a capsule or box to a
triangle BVH or a convex hull). :class:`TruthChecker` answers clearance, collision and
path queries.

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
  bisection down to edges ≤ ``PATCH_EDGE_M`` (1 mm, :mod:`sim.triangles`): pieces inside
  the ball are dropped, pieces outside kept, pieces still crossing kept whole. So the
  tested surface holds all of the part outside the ball plus a fringe of at most 1 mm
  inside it; no surface outside the ball is ignored. Arm bodies and obstacles never have
  a patch.

Speed: a conservative pre-filter (:mod:`sim.truth_prefilter`) clears what is certainly
far from everything and only the rest goes to coal. Every surface within reach of the
robot is sampled at points no farther than ``sample_m`` from any surface point; the
distance from x to the nearest sample minus ``sample_m`` bounds the distance from x to
the surface from below. A body whose bounding sphere, or else every sphere of its cover
(:func:`backend.planning.geometry.build_sphere_model`), is farther than its radius plus
the margin from every surface, and whose centre is not inside a closed obstacle, is
clear; the others get the exact distance.
"""

from __future__ import annotations

from typing import Any, Literal, NamedTuple

import coal
import numpy as np
from numpy.typing import ArrayLike, NDArray

from backend.core.arrays import F64, Bool
from backend.planning import (
    FLANGE,
    Primitive,
    build_sphere_model,
    frame_poses,
    segment_distance,
)
from backend.robot import UR10E, load_tool_calibration

from .configuration_check import sample_joint_path
from .errors import SimError
from .truth_prefilter import Prefilter
from .truth_scene import TrueScene, coal_pose
from .world import World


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


def _coal_shape(p: Primitive) -> Any:
    if p.kind == "capsule":
        return coal.Capsule(p.radius, 2.0 * p.half_length)
    return coal.Box(*(2.0 * p.half_extents))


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
        self._scene = TrueScene(
            world,
            station,
            sample_m=self.sample_m,
            sample_radius_m=self.reach_m + self.max_margin_m + 0.05,
            query_m=self.query_m,
        )
        self.object_names = self._scene.names
        self._shapes = [_coal_shape(p) for p in prims]
        self._T_prim = np.stack([p.T_frame_prim for p in prims])
        self._frame = np.array([p.frame for p in prims])
        self._tool = np.array([p.is_tool for p in prims])
        self._env_bodies = np.nonzero(self._frame != 0)[0]
        self._prefilter = Prefilter(m, self._scene, self._env_bodies)
        self._req = coal.DistanceRequest()
        self._res = coal.DistanceResult()
        self.stats = {"configs": 0, "exact_env": 0, "exact_self": 0}

    # -- poses --------------------------------------------------------------------------
    def _prim_poses(self, q: F64) -> F64:
        """(N, P, 4, 4) base-frame poses of every body."""
        F = frame_poses(q, self.robot)
        return np.asarray(F[:, self._frame] @ self._T_prim[None])

    def _exact(self, Tk: F64, k: int, j: int, cap: float, w: F64 | None, rho: float) -> float:
        """Exact distance [m] of body k posed at Tk (4, 4) to scene body j; ≤ 0 in contact.

        With a patch centre w the tool bodies see the part outside B(w, ρ), complete
        within ``cap`` of the body (a larger result only means "more than cap").
        """
        self.stats["exact_env"] += 1
        geometry = None
        if self._scene.bodies[j].is_part and w is not None and bool(self._tool[k]):
            lim = cap if np.isfinite(cap) else 1e3
            R = float(self.model.bound_radius[k])
            radius = float(np.linalg.norm(Tk[:3, 3] - w)) + R + lim
            geometry = self._scene.clipped_part(w, rho, radius)
            if geometry is None:
                return float("inf")
        return self._scene.distance(self._shapes[k], Tk, j, geometry)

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
        n_obj = len(self._scene.bodies)
        for s in range(0, len(Q), 1024):
            F = frame_poses(Q[s : s + 1024], self.robot)
            P = np.asarray(F[:, self._frame] @ self._T_prim[None])
            pc = None if patch is None else patch[s : s + 1024]
            lb, ub = self._prefilter.bounds(
                F, pc, rho, self.query_m, (0.005, 0.01, 0.02, 0.05, 0.1)
            )
            x = P[:, eb][:, :, :3, 3].reshape(-1, 3)
            lb[self._scene.inside_closed(x).reshape(lb.shape)] = -np.inf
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
            lb, _ = self._prefilter.bounds(F, pc, rho, margin, (margin,))
            inside = self._scene.inside_closed(P[:, eb][:, :, :3, 3].reshape(-1, 3)).reshape(
                lb.shape
            )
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
                        coal_pose(P[i, a]),
                        self._shapes[b],
                        coal_pose(P[i, b]),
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
        S, seg, t = sample_joint_path(Q, resolution_rad)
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
        seg_hit: Bool = np.zeros(len(Q) - 1, dtype=bool)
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


__all__ = ["PathCheck", "TruthChecker"]
