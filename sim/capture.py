"""Station captures: pose the D415 where the robot can take it, render, write the capture format.

``capture_station`` finds a camera pose looking at a target on the part from a
stand-off, checks the robot reaches it (analytic IK of
``T_base_flange = T_base_camera · inv(T_flange_camera)``, FK back), renders the
frame and adds the ground truth. ``write_capture``/``read_capture`` store it in the
format of ``docs/capture-format.md`` (the format real-camera uploads use too).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from numpy.typing import NDArray

from backend.core.transforms import invert_T, look_at, so3_exp, transform_points

from .camera import capture_frame, spec_from_scene
from .errors import SimError
from .scene import Scene, load_scene
from .world import MarkerTruth, World, build_world

F64 = NDArray[np.float64]
DEPTH_SCALE = 0.0001
"""Metres per unit of ``depth.png`` (RealSense's 100 µm unit)."""
Q_REF = np.array([np.pi, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0])
"""Default reference configuration (elbow up, arm toward base +x) for choosing an IK branch."""
_WELL_CONDITIONED = np.radians(10.0)
"""Elbow and wrist angles preferred at least this far from their singularities [rad]."""


@dataclass(frozen=True)
class Capture:
    """One RGB-D capture with its poses and (in simulation) the ground truth.

    Attributes:
        rgb: Colour image (H, W, 3) uint8.
        depth_m: Depth along the optical axis (H, W) float32 [m]; 0 = no data.
        K: Camera matrix (3, 3) [px].
        depth_scale: Metres per unit of the stored 16-bit depth.
        T_base_camera: Optical camera pose (4, 4) in the station's base frame.
        T_base_flange: Flange pose (4, 4) in the base frame (FK of ``joint_positions``).
        joint_positions: Robot configuration (6,) [rad].
        scene: Scene name.
        station: Station index.
        part_base: True part surface in the base frame (None for a real capture).
        markers_base: True marker corners in the base frame.
        joint_path_to_capture: Configurations (M, 6) [rad] the robot moved through, in
            order, to reach ``joint_positions`` (a joint-space polyline, the last row is
            ``joint_positions``); the volume the robot swept along it is free. None when
            unknown.
    """

    rgb: NDArray[np.uint8]
    depth_m: NDArray[np.float32]
    K: F64
    depth_scale: float
    T_base_camera: F64
    T_base_flange: F64
    joint_positions: F64
    scene: str
    station: int
    part_base: trimesh.Trimesh | None = None
    markers_base: tuple[MarkerTruth, ...] = ()
    joint_path_to_capture: F64 | None = None

    @property
    def width(self) -> int:
        return int(self.rgb.shape[1])

    @property
    def height(self) -> int:
        return int(self.rgb.shape[0])


def _as_world(scene: Scene | World | str | Path) -> World:
    if isinstance(scene, World):
        return scene
    if isinstance(scene, Scene):
        return build_world(scene)
    return build_world(load_scene(scene))


def default_target(world: World, station: int) -> tuple[F64, F64]:
    """The default view of a station: target point and outward normal (3,) in its base frame.

    The station's ``look_at`` (part frame) snapped onto the surface, or else the surface
    point nearest to 0.5 m above the base.
    """
    st = world.scene.stations[station]
    T_base_part = world.T_base_cell(station) @ world.T_cell_part
    if st.look_at is not None:
        T = world.part.frame_at(st.look_at)
        return transform_points(T_base_part, T[:3, 3][None])[0], T_base_part[:3, :3] @ T[:3, 2]
    return surface_near(world, station, np.array([0.0, 0.0, 0.5]))


def surface_near(world: World, station: int, p_base: F64) -> tuple[F64, F64]:
    """Closest point of the part surface to ``p_base`` and the face normal there (base frame)."""
    mesh = world.part_mesh_in_base(station)
    pts, _, tri = trimesh.proximity.closest_point(mesh, np.asarray(p_base, dtype=np.float64)[None])
    return pts[0], mesh.face_normals[tri[0]]


def collision_environment(world: World, station: int) -> list[Any]:
    """python-fcl objects of the part and every obstacle in station ``station``'s base frame."""
    from backend.planning.collision import fcl_mesh

    return [fcl_mesh(m.vertices, m.faces) for m in _scene_meshes(world, station)]


def _scene_meshes(world: World, station: int) -> list[trimesh.Trimesh]:
    """The part, then every obstacle (the floor included), in the station's base frame."""
    T = world.T_base_cell(station)
    meshes = [world.part_mesh_in_base(station)]
    for o in world.obstacles:
        m = o.mesh.copy()
        m.apply_transform(T)
        meshes.append(m)
    return meshes


class _Surfaces:
    """Conservative distance pre-filter on the true scene (Open3D ray-casting scenes).

    ``distance`` is the unsigned distance to every triangle of the part and the obstacles;
    ``inside`` tells whether a point lies inside a closed (watertight) obstacle, where an
    unsigned distance says nothing. Open3D works in float32; ``SLACK_M`` covers that.
    """

    SLACK_M = 1e-4

    def __init__(self, meshes: list[trimesh.Trimesh]) -> None:
        import open3d as o3d

        def scene(ms: list[trimesh.Trimesh]) -> Any:
            sc = o3d.t.geometry.RaycastingScene()
            for m in ms:
                sc.add_triangles(
                    o3d.core.Tensor.from_numpy(np.ascontiguousarray(m.vertices, dtype=np.float32)),
                    o3d.core.Tensor.from_numpy(np.ascontiguousarray(m.faces, dtype=np.uint32)),
                )
            return sc

        closed = [m for m in meshes[1:] if m.is_watertight]
        self._all = scene(meshes)
        self._closed = scene(closed) if closed else None
        self._o3d = o3d

    def distance(self, p: F64) -> F64:
        """Distance (N,) [m] from points (N, 3) to the nearest scene surface."""
        t = self._o3d.core.Tensor.from_numpy(np.ascontiguousarray(p, dtype=np.float32))
        return np.asarray(self._all.compute_distance(t).numpy(), dtype=np.float64)

    def inside(self, p: F64) -> NDArray[np.bool_]:
        """(N,) True for points (N, 3) inside a closed obstacle."""
        if self._closed is None:
            return np.zeros(len(p), dtype=bool)
        t = self._o3d.core.Tensor.from_numpy(np.ascontiguousarray(p, dtype=np.float32))
        return np.asarray(self._closed.compute_occupancy(t).numpy() > 0.5)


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
        env: FCL objects of the part and obstacles (see :func:`collision_environment`).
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
        from backend.planning.collision import FclRobot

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

        from backend.planning.geometry import frame_poses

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
        return clear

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


def station_check(world: World, station: int, *, tool: str = "cw_probe") -> ConfigurationCheck:
    """The exact check of :class:`ConfigurationCheck` for a station, with the pre-filter."""
    meshes = _scene_meshes(world, station)
    from backend.planning.collision import fcl_mesh

    env = [fcl_mesh(m.vertices, m.faces) for m in meshes]
    return ConfigurationCheck(env, tool=tool, meshes=meshes)


def elbow_up(q: F64) -> NDArray[np.bool_]:
    """(N,) True where the elbow lies above the shoulder–wrist line (configurations (N, 6))."""
    from backend.robot import link_poses

    L = link_poses(np.asarray(q, dtype=np.float64).reshape(-1, 6))
    sh, el, wr = L[:, 2, :3, 3], L[:, 3, :3, 3], L[:, 4, :3, 3]
    d = wr - sh
    t = np.einsum("ni,ni->n", el - sh, d) / np.maximum(np.einsum("ni,ni->n", d, d), 1e-12)
    return np.asarray(el[:, 2] > sh[:, 2] + t * d[:, 2])


def reachable_camera_pose(
    target_base: F64,
    normal_base: F64,
    distance_m: float,
    T_flange_camera: F64,
    *,
    q_ref: F64 = Q_REF,
    check: ConfigurationCheck | None = None,
) -> tuple[F64, F64, F64]:
    """A camera pose looking at a target that the UR10e reaches, with its configuration.

    Views along the normal first, then tilted toward the base and rolled about the optical
    axis. Every non-singular IK solution of every view (each joint in the wrap nearest
    ``q_ref`` within the joint ranges) is a candidate; the first free of collision is
    taken in this order: elbow-up and well-conditioned (elbow and wrist at least 10° from
    their singularities), elbow-up, well-conditioned, the rest; then an image within 60°
    of upright (camera roll) before a sideways or inverted one; then the nearest to
    ``q_ref``; then the earlier view.

    Args:
        target_base: Point (3,) to look at, base frame [m].
        normal_base: Outward surface normal (3,) there.
        distance_m: Camera stand-off from the target [m].
        T_flange_camera: Camera optical frame on the flange (4, 4).
        q_ref: Reference configuration for the choice among IK branches and wraps.
        check: Exact collision test (self, part and obstacles); None skips it.

    Returns:
        ``(T_base_camera, T_base_flange, q)`` with ``fk(q) · T_flange_camera == T_base_camera``
        and ``q`` within the joint ranges.

    Raises:
        SimError: If no tried view is reachable (collision-free when ``check`` is given).
    """
    from backend.robot import fk, ik_flange, nearest_solution

    n = np.asarray(normal_base, dtype=np.float64)
    n = n / np.linalg.norm(n)
    to_base = -np.asarray(target_base, dtype=np.float64)
    to_base /= np.linalg.norm(to_base)
    axis = np.cross(n, to_base)
    axis = axis / np.linalg.norm(axis) if np.linalg.norm(axis) > 1e-9 else np.array([0, 0, 1.0])
    candidates = []
    rolls = np.radians([0.0, 30.0, -30.0, 60.0, -60.0, 90.0, -90.0, 180.0])
    for tilt in np.radians([0.0, 10.0, 20.0, 30.0, 40.0, -10.0, -20.0]):
        view = so3_exp(axis * tilt) @ n
        eye = target_base + distance_m * view
        for roll in rolls:
            T_cam = look_at(eye, target_base)
            T_cam[:3, :3] = T_cam[:3, :3] @ so3_exp(np.array([0.0, 0.0, roll]))
            candidates.append(T_cam)
    T_cams = np.stack(candidates)
    res = ik_flange(T_cams @ invert_T(T_flange_camera))
    view_i, branch = np.nonzero(res.valid & ~res.singular)
    ref = np.asarray(q_ref, dtype=np.float64)
    sols = nearest_solution(res.q[view_i, branch][:, None, :], ref)  # each branch on its own
    keep = np.all(np.isfinite(sols), axis=1)
    view_i, sols = view_i[keep], sols[keep]
    if len(sols):
        well = np.all(np.abs(np.sin(sols[:, [2, 4]])) >= np.sin(_WELL_CONDITIONED), axis=1)
        up = elbow_up(sols)
        tier = np.where(up, 0, 2) + np.where(well, 0, 1)
        sideways = np.abs(rolls[view_i % len(rolls)]) > np.radians(60.0) + 1e-9
        order = np.lexsort((view_i, np.linalg.norm(sols - ref, axis=1), sideways, tier))
        for s in range(0, len(order), 16):  # checked in rank order, a few at a time
            idx = order[s : s + 16]
            free = np.ones(len(idx), dtype=bool) if check is None else check.free_many(sols[idx])
            if free.any():
                k = int(idx[int(np.argmax(free))])
                q = sols[k]
                T_flange = fk(q)[0]
                T_cam = T_flange @ T_flange_camera
                if not np.allclose(T_cam, T_cams[view_i[k]], atol=1e-9):
                    raise SimError("IK and FK disagree on the camera pose")  # a kinematics bug
                return T_cam, T_flange, q
    raise SimError(
        f"no reachable{' collision-free' if check is not None else ''} camera pose at "
        f"{distance_m:.2f} m from target {np.round(target_base, 3)}",
        field="look_at",
    )


def home_configuration(target_base: F64) -> F64:
    """The default home (6,): the upright, elbow-up UR pose turned to face a point.

    ``[θ1, -π/2, 0, -π/2, 0, 0]`` with θ1 such that the arm's plane faces ``target_base``
    (at θ1 = 0 a UR arm reaches along the base's -x, so θ1 = azimuth + π).
    """
    from backend.robot import wrap_to_pi

    t = np.asarray(target_base, dtype=np.float64)
    th1 = float(wrap_to_pi(np.arctan2(t[1], t[0]) + np.pi))
    return np.array([th1, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0])


def free_home(check: ConfigurationCheck, target_base: F64) -> F64 | None:
    """A collision-free home near :func:`home_configuration`, or None.

    Tries the default, then joint 1 turned by up to ±90° and other upright wrist poses.
    """
    from backend.robot import wrap_to_pi

    base = home_configuration(target_base)
    tries = []
    for wrist in ((-np.pi / 2, 0.0, 0.0), (-np.pi / 2, -np.pi / 2, 0.0), (0.0, -np.pi / 2, 0.0)):
        for turn in np.radians([0, 15, -15, 30, -30, 45, -45, 60, -60, 90, -90]):
            q = base.copy()
            q[0] = wrap_to_pi(base[0] + turn)
            q[3:] = wrist
            tries.append(q)
    Q = np.stack(tries)
    free = check.free_many(Q)
    return Q[int(np.argmax(free))].copy() if free.any() else None


def joint_path_to(
    check: ConfigurationCheck,
    q_start: F64,
    q_goal: F64,
    *,
    seed: int = 0,
    n_candidates: int = 256,
    rrt_time_s: float = 5.0,
) -> F64 | None:
    """A collision-free joint-space polyline (M, 6) from ``q_start`` to ``q_goal``, or None.

    The straight joint line if :meth:`ConfigurationCheck.path_free`; otherwise through one,
    then two intermediate configurations (structured ones — joint 1 turned first or last,
    the arm upright over the goal's wrist — and seeded random ones about the midpoint,
    collision-free and within the joint ranges, shortest path first); otherwise OMPL's
    RRT-Connect, its path cut to the fewest vertices whose segments are free.

    Args:
        check: The exact test (margins kept at every sampled state).
        q_start: Start configuration (6,) [rad], free and within the ranges.
        q_goal: Goal configuration (6,) [rad], free and within the ranges.
        seed: Seed of the random intermediates and of RRT-Connect.
        n_candidates: Random intermediates drawn.
        rrt_time_s: RRT-Connect's time budget [s].
    """
    from backend.robot import UR10E

    a = np.asarray(q_start, dtype=np.float64)
    b = np.asarray(q_goal, dtype=np.float64)
    if check.path_free(np.stack([a, b])):
        return np.stack([a, b])
    rng = np.random.default_rng(seed)
    up = np.array([-np.pi / 2, 0.0])
    structured = [
        np.r_[b[0], a[1:]],
        np.r_[a[0], b[1:]],
        np.r_[b[0], up, b[3:]],
        np.r_[a[0], up, b[3:]],
        np.r_[b[:3], a[3:]],
        np.r_[a[:3], b[3:]],
    ]
    t = rng.uniform(0.2, 0.8, (n_candidates, 1))
    random = a + t * (b - a) + rng.normal(0.0, 0.6, (n_candidates, 6))
    V = np.vstack([np.stack(structured), random])
    lo, hi = UR10E.q_min, UR10E.q_max
    V = V[np.all((V - lo >= 0.0) & (hi - V >= 0.0), axis=1)]
    V = V[check.free_many(V)]
    ends = {-1: a, -2: b}
    cache: dict[tuple[int, int], bool] = {}

    def seg(i: int, j: int) -> bool:  # -1: start, -2: goal, k >= 0: V[k]
        key = (min(i, j), max(i, j))
        if key not in cache:
            cache[key] = check.path_free(np.stack([ends.get(i, V[i]), ends.get(j, V[j])]))
        return cache[key]

    d_a = np.linalg.norm(V - a, axis=1)
    d_b = np.linalg.norm(V - b, axis=1)
    tried = [int(k) for k in np.argsort(d_a + d_b, kind="stable")[:24]]
    for k in tried:
        if seg(-1, k) and seg(k, -2):
            return np.stack([a, V[k], b])
    firsts = [k for k in tried if cache.get((-1, k), False)]
    lasts = [k for k in tried if cache.get((-2, k), False)]
    pairs = sorted(
        (float(d_a[i] + np.linalg.norm(V[i] - V[j]) + d_b[j]), i, j)
        for i in firsts
        for j in lasts
        if i != j
    )
    for _, i, j in pairs[:24]:
        if seg(i, j):
            return np.stack([a, V[i], V[j], b])
    path = _rrt_connect(check, a, b, seed=seed, time_limit_s=rrt_time_s)
    return None if path is None else _fewest_vertices(check, path)


def _rrt_connect(
    check: ConfigurationCheck, a: F64, b: F64, *, seed: int, time_limit_s: float
) -> F64 | None:
    """OMPL RRT-Connect in the joint ranges; an edge is valid when :meth:`path_free`."""
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    from backend.robot import UR10E

    ou.setLogLevel(ou.LOG_NONE)
    ou.RNG.setSeed(int(seed) + 1)
    space = ob.RealVectorStateSpace(6)
    bounds = ob.RealVectorBounds(6)
    for j in range(6):
        bounds.setLow(j, float(UR10E.q_min[j]))
        bounds.setHigh(j, float(UR10E.q_max[j]))
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)

    def arr(state: Any) -> F64:
        return np.array([state[j] for j in range(6)])

    class Edges(ob.MotionValidator):
        def checkMotion(self, s1: Any, s2: Any, *args: Any) -> bool:
            return check.path_free(np.stack([arr(s1), arr(s2)]))

    si.setStateValidityChecker(lambda s: check.free(arr(s)))
    si.setMotionValidator(Edges(si))
    si.setup()
    ss = og.SimpleSetup(si)
    start, goal = space.allocState(), space.allocState()
    for j in range(6):
        start[j], goal[j] = float(a[j]), float(b[j])
    ss.setStartAndGoalStates(start, goal)
    planner = og.RRTConnect(si)
    planner.setRange(0.6)
    ss.setPlanner(planner)
    if not ss.solve(time_limit_s) or not ss.haveExactSolutionPath():
        return None
    p = ss.getSolutionPath()
    return np.array([arr(p.getState(i)) for i in range(p.getStateCount())])


def _fewest_vertices(check: ConfigurationCheck, path: F64) -> F64:
    """The path's vertices kept greedily: from each, the farthest one it reaches freely."""
    out, i = [path[0]], 0
    while i < len(path) - 1:
        j = len(path) - 1
        while j > i + 1 and not check.path_free(np.stack([path[i], path[j]])):
            j -= 1
        out.append(path[j])
        i = j
    return np.stack(out)


def capture_station(
    scene: Scene | World | str | Path,
    station: int | str,
    *,
    look_at: F64 | None = None,
    distance: float | None = None,
    seed: int = 0,
    tool: str = "cw_probe",
) -> Capture:
    """Take a simulated capture at a station.

    The robot starts at the station's home (:func:`free_home`) and moves to a
    collision-free capture configuration (exact FCL test of arm + tool against itself,
    the part and the obstacles, see :class:`ConfigurationCheck`) along a checked joint
    path (:func:`joint_path_to`), kept as ``joint_path_to_capture``.

    Args:
        scene: A scene, a built world, or a scene name / file.
        station: Station index or name.
        look_at: Target (3,) in the station's base frame [m]; default: the station's view.
        distance: Camera stand-off [m]; default: the station's ``distance``.
        seed: Combined with the scene's camera seed for the noise.
        tool: Tool calibration name.
    """
    world = _as_world(scene)
    k = world.scene.station_index(station)
    T_base_camera, T_base_flange, q, path = _station_capture(
        world, k, look_at=look_at, distance=distance, tool=tool
    )
    rng = np.random.default_rng([world.scene.camera.seed, seed])
    spec = spec_from_scene(world)
    frame = capture_frame(world, k, T_base_camera, rng, spec)
    return Capture(
        rgb=frame.rgb,
        depth_m=frame.depth_m,
        K=frame.intrinsics.K,
        depth_scale=DEPTH_SCALE,
        T_base_camera=T_base_camera,
        T_base_flange=T_base_flange,
        joint_positions=q,
        scene=world.scene.name,
        station=k,
        part_base=world.part_mesh_in_base(k),
        markers_base=tuple(world.markers_in_base(k)),
        joint_path_to_capture=path,
    )


def station_configuration(
    world: World,
    station: int,
    *,
    look_at: F64 | None = None,
    distance: float | None = None,
    tool: str = "cw_probe",
) -> tuple[F64, F64, F64]:
    """The camera pose, flange pose and collision-free configuration of a station capture.

    Args:
        world: The built scene.
        station: Station index.
        look_at: Target (3,) in the station's base frame [m]; default: the station's view.
        distance: Camera stand-off [m]; default: the station's ``distance``.
        tool: Tool calibration name.

    Returns:
        ``(T_base_camera, T_base_flange, q)``, see :func:`reachable_camera_pose` (the
        reference configuration is the station's home).
    """
    return _station_capture(
        world, station, look_at=look_at, distance=distance, tool=tool, with_path=False
    )[:3]


def _station_capture(
    world: World,
    station: int,
    *,
    look_at: F64 | None,
    distance: float | None,
    tool: str,
    with_path: bool = True,
) -> tuple[F64, F64, F64, F64 | None]:
    from backend.robot import load_tool_calibration

    k = station
    cal = load_tool_calibration(tool)
    if look_at is None:
        target, normal = default_target(world, k)
    else:
        target = np.asarray(look_at, dtype=np.float64)
        p, normal = surface_near(world, k, target)
        if np.linalg.norm(p - target) > 0.05:  # not on the part: look from the base's side
            normal = -target / np.linalg.norm(target)
    dist = world.scene.stations[k].distance if distance is None else float(distance)
    check = station_check(world, k, tool=tool)
    home = free_home(check, target)
    ref = home_configuration(target) if home is None else home
    T_cam, T_flange, q = reachable_camera_pose(
        target, normal, dist, cal.T_flange_camera, q_ref=ref, check=check
    )
    if not with_path:
        return T_cam, T_flange, q, None
    path = None if home is None else joint_path_to(check, home, q)
    return T_cam, T_flange, q, (q[None].copy() if path is None else path)


def write_capture(capture: Capture, out_dir: str | Path) -> Path:
    """Write ``rgb.png``, ``depth.png``, ``camera.json`` and ``truth/`` into ``out_dir``."""
    import cv2

    out = Path(out_dir)
    (out / "truth").mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out / "rgb.png"), capture.rgb[:, :, ::-1])
    units = np.rint(capture.depth_m.astype(np.float64) / capture.depth_scale)
    cv2.imwrite(str(out / "depth.png"), np.clip(units, 0, 65535).astype(np.uint16))
    meta: dict[str, Any] = {
        "width": capture.width,
        "height": capture.height,
        "K": capture.K.tolist(),
        "depth_scale": capture.depth_scale,
        "T_base_camera": capture.T_base_camera.tolist(),
        "T_base_flange": capture.T_base_flange.tolist(),
        "joint_positions": capture.joint_positions.tolist(),
        "scene": capture.scene,
        "station": capture.station,
    }
    if capture.joint_path_to_capture is not None:
        meta["joint_path_to_capture"] = np.asarray(capture.joint_path_to_capture).tolist()
    (out / "camera.json").write_text(json.dumps(meta, indent=2))
    if capture.part_base is not None:
        capture.part_base.export(out / "truth" / "part_base.ply")
    markers = [
        {"payload": m.payload, "corners_base": m.corners_cell.tolist()}
        for m in capture.markers_base
    ]
    (out / "truth" / "markers.json").write_text(
        json.dumps({"frame": "base", "markers": markers}, indent=2)
    )
    return out


def read_capture(in_dir: str | Path) -> Capture:
    """Read a capture written by :func:`write_capture` (truth files are optional)."""
    import cv2

    d = Path(in_dir)
    try:
        meta = json.loads((d / "camera.json").read_text())
        bgr = cv2.imread(str(d / "rgb.png"), cv2.IMREAD_COLOR)
        depth = cv2.imread(str(d / "depth.png"), cv2.IMREAD_UNCHANGED)
    except (OSError, json.JSONDecodeError) as exc:
        raise SimError(f"cannot read capture in {str(d)!r}: {exc}", field="capture") from None
    if bgr is None or depth is None or depth.dtype != np.uint16:
        raise SimError(f"{str(d)!r} needs an RGB rgb.png and a uint16 depth.png", field="capture")
    part = None
    if (d / "truth" / "part_base.ply").exists():
        part = trimesh.load_mesh(d / "truth" / "part_base.ply", process=False)
    markers: tuple[MarkerTruth, ...] = ()
    if (d / "truth" / "markers.json").exists():
        mj = json.loads((d / "truth" / "markers.json").read_text())
        markers = tuple(
            MarkerTruth(m["payload"], np.asarray(m["corners_base"], dtype=np.float64))
            for m in mj["markers"]
        )
    scale = float(meta["depth_scale"])
    path = meta.get("joint_path_to_capture")
    return Capture(
        rgb=np.ascontiguousarray(bgr[:, :, ::-1]),
        depth_m=(depth.astype(np.float64) * scale).astype(np.float32),
        K=np.asarray(meta["K"], dtype=np.float64),
        depth_scale=scale,
        T_base_camera=np.asarray(meta["T_base_camera"], dtype=np.float64),
        T_base_flange=np.asarray(meta["T_base_flange"], dtype=np.float64),
        joint_positions=np.asarray(meta["joint_positions"], dtype=np.float64),
        scene=str(meta.get("scene", "")),
        station=int(meta.get("station", 0)),
        part_base=part,
        markers_base=markers,
        joint_path_to_capture=None if path is None else np.asarray(path, dtype=np.float64),
    )


def project_points(K: F64, T_base_camera: F64, points_base: F64) -> F64:
    """Pixel coordinates (N, 2) of base-frame points (N, 3) (pinhole, no distortion)."""
    p = transform_points(invert_T(T_base_camera), points_base)
    uvw = p @ np.asarray(K).T
    return uvw[:, :2] / uvw[:, 2:3]


__all__ = [
    "DEPTH_SCALE",
    "Capture",
    "ConfigurationCheck",
    "capture_station",
    "collision_environment",
    "default_target",
    "elbow_up",
    "free_home",
    "home_configuration",
    "interpolate_joint_path",
    "joint_path_to",
    "project_points",
    "reachable_camera_pose",
    "read_capture",
    "station_check",
    "station_configuration",
    "write_capture",
]
