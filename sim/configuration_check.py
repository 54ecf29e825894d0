"""Exact robot + tool configuration checks against a station's scene (python-fcl).

:class:`ConfigurationCheck` tests whether UR10e configurations keep a margin to the part,
the obstacles and the robot itself, with an optional conservative pre-filter on the
true triangle meshes (Open3D ray-casting scenes) that clears most bodies before FCL;
:func:`interpolate_joint_path` samples a joint polyline finely enough that keeping the
margin at every sampled state keeps it along the whole motion; :func:`station_check`
builds the check of one station. Used to pick and reach capture configurations
(:mod:`sim.station_pose`, :mod:`sim.capture_path`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import open3d as o3d
import trimesh
from numpy.typing import NDArray

from backend.core.arrays import F64

from .world import World, raycasting_scene


class _Surfaces:
    """Conservative distance pre-filter on the true scene (Open3D ray-casting scenes).

    ``distance`` is the unsigned distance to every triangle of the part and the obstacles;
    ``inside`` tells whether a point lies inside a closed (watertight) obstacle, where an
    unsigned distance says nothing. Open3D works in float32; ``SLACK_M`` covers that.
    """

    SLACK_M = 1e-4

    def __init__(self, meshes: list[trimesh.Trimesh]) -> None:
        closed = [m for m in meshes[1:] if m.is_watertight]
        self._all = raycasting_scene(meshes)
        self._closed = raycasting_scene(closed) if closed else None

    def distance(self, p: F64) -> F64:
        """Distance (N,) [m] from points (N, 3) to the nearest scene surface."""
        t = o3d.core.Tensor.from_numpy(np.ascontiguousarray(p, dtype=np.float32))
        return np.asarray(self._all.compute_distance(t).numpy(), dtype=np.float64)

    def inside(self, p: F64) -> NDArray[np.bool_]:
        """(N,) True for points (N, 3) inside a closed obstacle."""
        if self._closed is None:
            return np.zeros(len(p), dtype=bool)
        t = o3d.core.Tensor.from_numpy(np.ascontiguousarray(p, dtype=np.float32))
        return np.asarray(self._closed.compute_occupancy(t).numpy() > 0.5, dtype=bool)


class ConfigurationCheck:
    """Exact (FCL) test of robot + tool configurations against a scene and themselves.

    With ``meshes`` (the scene's triangle meshes, as :func:`station_check` gives them) a
    conservative pre-filter clears most bodies first: a body is clear when its bounding
    sphere, or else every sphere of its cover (``backend.planning.geometry``), lies farther
    than its radius plus the margin from every scene surface and outside every closed
    obstacle; only the other bodies go to FCL. A cover sphere's centre inside a closed
    obstacle is a collision (the body penetrates it), which FCL's mesh distance alone
    would not see.

    Args:
        env: FCL objects of the part and obstacles (see :func:`sim.capture.collision_environment`).
        tool: Tool calibration name.
        margin_m: Smallest allowed distance to the environment [m].
        self_margin_m: Smallest allowed distance between robot bodies at least three
            links apart [m] (the planner's self-collision test).
        meshes: The same scene as triangle meshes, for the pre-filter; None checks every
            body exactly.
    """

    def __init__(
        self,
        env: list[Any],
        *,
        tool: str = "cw_probe",
        margin_m: float = 0.02,
        self_margin_m: float = 0.01,
        meshes: list[trimesh.Trimesh] | None = None,
    ) -> None:
        from backend.planning import FclRobot

        self.env = env
        self.robot = FclRobot(tool)
        self.margin_m = float(margin_m)
        self.self_margin_m = float(self_margin_m)
        self._surfaces = None if meshes is None else _Surfaces(meshes)
        m = self.robot.model
        self._T_prim = np.stack([p.T_frame_prim for p in m.primitives])
        self._frame = np.array([p.frame for p in m.primitives])
        cover = ~m.contact  # the fine covers next to the tcp are for contact patches only
        self._cover_frame = m.frame[cover]
        self._cover_centre = m.center_local[cover]
        self._cover_radius = m.radius[cover]
        self._cover_prim = m.prim[cover]
        self.lever_m = _lever_arms(m.frame[cover], m.center_local[cover], m.radius[cover])

    def free(self, q: F64) -> bool:
        """True when configuration (6,) [rad] keeps both margins."""
        return bool(self.free_many(np.asarray(q, dtype=np.float64).reshape(1, 6))[0])

    def free_many(self, q: F64) -> NDArray[np.bool_]:
        """(N,) True where configurations (N, 6) [rad] keep both margins."""
        import fcl

        from backend.planning import frame_poses

        Q = np.asarray(q, dtype=np.float64).reshape(-1, 6)
        n = len(Q)
        m = self.robot.model
        F = frame_poses(Q)
        P = F[:, self._frame] @ self._T_prim  # (N, B, 4, 4) body poses
        hit = np.zeros(n, dtype=bool)
        objs = self.robot.objects
        req = fcl.DistanceRequest()

        def pose(i: int, k: int) -> Any:
            o = objs[k]
            o.setTransform(fcl.Transform(P[i, k, :3, :3], P[i, k, :3, 3]))
            return o

        # Self: bounding spheres first, FCL where they come within the margin.
        A, B = m.self_pairs[:, 0], m.self_pairs[:, 1]
        c = P[:, :, :3, 3]
        near = np.linalg.norm(c[:, A] - c[:, B], axis=-1) <= (
            m.bound_radius[A] + m.bound_radius[B] + self.self_margin_m
        )
        for i, j in zip(*np.nonzero(near), strict=True):
            if hit[i]:
                continue
            oa, ob = pose(i, int(A[j])), pose(i, int(B[j]))
            if fcl.distance(oa, ob, req, fcl.DistanceResult()) <= self.self_margin_m:
                hit[i] = True

        # Environment (the base stands on its pedestal and is left out).
        moving = self._frame != 0
        clear = np.zeros((n, len(self._frame)), dtype=bool)
        if self._surfaces is not None:
            clear = self._prefilter(F, c, hit)
        for i, k in zip(*np.nonzero(~clear & moving[None, :]), strict=True):
            if hit[i]:
                continue
            o = pose(i, int(k))
            for e in self.env:
                if fcl.distance(o, e, req, fcl.DistanceResult()) <= self.margin_m:
                    hit[i] = True
                    break
        return ~hit

    def _prefilter(self, F: F64, c: F64, hit: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """(N, B) True for bodies certainly farther than the margin from the scene.

        Marks ``hit`` where a moving body's cover sphere has its centre inside a closed
        obstacle.
        """
        assert self._surfaces is not None
        sf, m = self._surfaces, self.robot.model
        n, nb = c.shape[:2]
        need = self.margin_m + sf.SLACK_M
        far = sf.distance(c.reshape(-1, 3)).reshape(n, nb) >= m.bound_radius + need
        within = sf.inside(c.reshape(-1, 3)).reshape(n, nb) & (self._frame != 0)
        hit |= np.any(far & within, axis=1)  # a whole body inside a closed obstacle
        clear = far & ~within
        moving = self._frame[self._cover_prim] != 0
        rows, cols = np.nonzero(~clear[:, self._cover_prim] & moving)
        if rows.size:
            fr = self._cover_frame[cols]
            x = (F[rows, fr, :3, :3] @ self._cover_centre[cols][:, :, None])[:, :, 0]
            x += F[rows, fr, :3, 3]
            inside = sf.inside(x)
            hit[rows[inside]] = True
            ok = (sf.distance(x) >= self._cover_radius[cols] + need) & ~inside
            # a body not clear by its bounding sphere is clear when all its spheres are
            every = np.ones((n, nb), dtype=bool)
            np.logical_and.at(every, (rows, self._cover_prim[cols]), ok)
            clear |= every
        return np.asarray(clear, dtype=bool)

    def path_free(self, path: F64, *, max_step_rad: float = 0.01) -> bool:
        """True when a joint-space polyline (M, 6) is free along its sampled states.

        Each segment is sampled (:func:`interpolate_joint_path`) so that no joint moves
        more than ``max_step_rad`` and no point of the robot moves more than the margin
        between neighbouring states; with the margin kept at every state the volume swept
        between them is free too. Sparse states are tested first, so a collision is found
        early.
        """
        S = interpolate_joint_path(
            path, max_step_rad=max_step_rad, lever_m=self.lever_m, max_move_m=self._max_move()
        )
        stride = 16
        order = [S[::stride], np.delete(S, np.s_[::stride], axis=0)]
        return all(bool(self.free_many(part).all()) for part in order if len(part))

    def _max_move(self) -> float:
        # d(state k) + d(state k+1) >= 2·margin > a point's move between them
        return 0.75 * min(2.0 * self.margin_m, 2.0 * self.self_margin_m)


def _lever_arms(frame: NDArray[np.int64], centre: F64, radius: F64) -> F64:
    """(6,) Upper bound [m] on the distance of any robot point from each joint's axis.

    A point on frame f lies at most the sum of the link offsets from joint j's frame up to
    frame f, plus its sphere's centre distance and radius, from joint j's axis; a joint
    step Δ moves it at most that times Δ.
    """
    from backend.robot import UR10E

    # offset from link frame i to i + 1 (i = 0..5), then wrist_3_link -> flange (a6)
    off = np.array([np.linalg.norm(UR10E.joint_origin(i)[:3, 3]) for i in range(6)])
    off = np.r_[off, abs(UR10E.a[5])]
    reach = np.linalg.norm(centre, axis=1) + radius
    out = np.zeros(6)
    for j in range(6):  # joint j turns frames j+1 .. 7
        on = frame >= j + 1
        to = np.array([off[j + 1 : f].sum() for f in frame[on]])
        out[j] = float(np.max(to + reach[on])) if on.any() else 0.0
    return out


def interpolate_joint_path(
    path: F64, *, max_step_rad: float, lever_m: F64, max_move_m: float
) -> F64:
    """States (K, 6) along a joint-space polyline (M, 6), both ends of every segment.

    Segments are cut so that between neighbouring states no joint moves more than
    ``max_step_rad`` and ``Σ_j lever_m[j]·|Δq_j|`` (a bound on how far any robot point
    moves) stays within ``max_move_m``.
    """
    Q = np.asarray(path, dtype=np.float64).reshape(-1, 6)
    if len(Q) < 2:
        return Q.copy()
    dq = np.abs(np.diff(Q, axis=0))
    n = np.maximum(
        np.ceil(np.maximum(dq.max(axis=1) / max_step_rad, dq @ lever_m / max_move_m)), 1
    ).astype(np.int64)
    seg = np.repeat(np.arange(len(n)), n)
    t = np.concatenate([np.arange(k) / k for k in n])
    S = Q[seg] + t[:, None] * (Q[seg + 1] - Q[seg])
    return np.vstack([S, Q[-1:]])


def sample_joint_path(path: F64, resolution_rad: float) -> tuple[F64, NDArray[np.int64], F64]:
    """States along a joint polyline (P ≥ 2, 6) at a joint resolution, segment by segment.

    Each segment is cut into the fewest equal steps in which no joint moves more than
    ``resolution_rad``; both ends of every segment are states (an inner vertex twice).

    Returns:
        ``(states (S, 6) [rad], segment (S,), fraction (S,))``: the segment of each state
        and how far along it the state lies (0 at its start, 1 at its end).
    """
    Q = np.asarray(path, dtype=np.float64).reshape(-1, 6)
    steps = np.maximum(
        np.ceil(np.abs(np.diff(Q, axis=0)).max(axis=1) / resolution_rad).astype(np.int64), 1
    )
    seg = np.repeat(np.arange(len(steps)), steps + 1)
    t = np.concatenate([np.linspace(0.0, 1.0, k + 1) for k in steps])
    return Q[seg] + t[:, None] * (Q[seg + 1] - Q[seg]), seg, t


def station_check(world: World, station: int, *, tool: str = "cw_probe") -> ConfigurationCheck:
    """The exact check of :class:`ConfigurationCheck` for a station, with the pre-filter."""
    from backend.planning import fcl_mesh

    meshes = world.scene_meshes_in_base(station)
    env = [fcl_mesh(m.vertices, m.faces) for m in meshes]
    return ConfigurationCheck(env, tool=tool, meshes=meshes)


__all__ = [
    "ConfigurationCheck",
    "interpolate_joint_path",
    "sample_joint_path",
    "station_check",
]
