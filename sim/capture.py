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
"""Reference configuration (elbow up, arm toward base +x) for choosing an IK branch."""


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

    T = world.T_base_cell(station)
    meshes = [world.part_mesh_in_base(station)]
    for o in world.obstacles:
        m = o.mesh.copy()
        m.apply_transform(T)
        meshes.append(m)
    return [fcl_mesh(m.vertices, m.faces) for m in meshes]


class ConfigurationCheck:
    """Exact (FCL) test of robot + tool configurations against a scene and themselves.

    Args:
        env: FCL objects of the part and obstacles (see :func:`collision_environment`).
        tool: Tool calibration name.
        margin_m: Smallest allowed distance to the environment [m].
        self_margin_m: Smallest allowed distance between robot bodies at least three
            links apart [m] (the planner's self-collision test).
    """

    def __init__(
        self,
        env: list[Any],
        *,
        tool: str = "cw_probe",
        margin_m: float = 0.02,
        self_margin_m: float = 0.01,
    ) -> None:
        from backend.planning.collision import FclRobot

        self.env = env
        self.robot = FclRobot(tool)
        self.margin_m = float(margin_m)
        self.self_margin_m = float(self_margin_m)

    def free(self, q: F64) -> bool:
        """True when configuration (6,) [rad] keeps both margins."""
        import fcl

        r = self.robot
        r.set_configuration(q)
        objs, prims = r.objects, r.model.primitives
        for a, b in r.model.self_pairs:
            res = fcl.DistanceResult()
            if fcl.distance(objs[a], objs[b], fcl.DistanceRequest(), res) <= self.self_margin_m:
                return False
        for o, p in zip(objs, prims, strict=True):
            if p.frame == 0:  # the base stands on its pedestal
                continue
            for e in self.env:
                res = fcl.DistanceResult()
                if fcl.distance(o, e, fcl.DistanceRequest(), res) <= self.margin_m:
                    return False
        return True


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
    axis until the analytic IK has a non-singular solution that is free of collision.
    Among a view's solutions (every branch, each joint in the wrap nearest ``q_ref``)
    elbow-up ones come first, then the nearest to ``q_ref``.

    Args:
        target_base: Point (3,) to look at, base frame [m].
        normal_base: Outward surface normal (3,) there.
        distance_m: Camera stand-off from the target [m].
        T_flange_camera: Camera optical frame on the flange (4, 4).
        q_ref: Reference configuration for the choice among IK branches.
        check: Exact collision test (self, part and obstacles); None skips it.

    Returns:
        ``(T_base_camera, T_base_flange, q)`` with ``fk(q) · T_flange_camera == T_base_camera``.

    Raises:
        SimError: If no tried view is reachable (collision-free when ``check`` is given).
    """
    from backend.robot import IKStatus, fk, ik_flange, nearest_solution

    n = np.asarray(normal_base, dtype=np.float64)
    n = n / np.linalg.norm(n)
    to_base = -np.asarray(target_base, dtype=np.float64)
    to_base /= np.linalg.norm(to_base)
    axis = np.cross(n, to_base)
    axis = axis / np.linalg.norm(axis) if np.linalg.norm(axis) > 1e-9 else np.array([0, 0, 1.0])
    candidates = []
    for tilt in np.radians([0.0, 10.0, 20.0, 30.0, 40.0, -10.0, -20.0]):
        view = so3_exp(axis * tilt) @ n
        eye = target_base + distance_m * view
        for roll in np.radians([0.0, 30.0, -30.0, 60.0, -60.0, 90.0, -90.0, 180.0]):
            T_cam = look_at(eye, target_base)
            T_cam[:3, :3] = T_cam[:3, :3] @ so3_exp(np.array([0.0, 0.0, roll]))
            candidates.append(T_cam)
    T_cams = np.stack(candidates)
    T_flanges = T_cams @ invert_T(T_flange_camera)
    res = ik_flange(T_flanges)
    ok = res.valid & ~res.singular
    ref = np.asarray(q_ref, dtype=np.float64)
    for i in range(len(T_cams)):
        if res.status[i] == IKStatus.UNREACHABLE or not np.any(ok[i]):
            continue
        # every branch in the wrap nearest the reference
        sols = np.stack([nearest_solution(res.q[i, b][None], ref) for b in np.nonzero(ok[i])[0]])
        sols = sols[np.all(np.isfinite(sols), axis=1)]
        if sols.shape[0] == 0:
            continue
        order = np.lexsort((np.linalg.norm(sols - ref, axis=1), ~elbow_up(sols)))
        for q in sols[order]:
            if check is not None and not check.free(q):
                continue
            T_flange = fk(q)[0]
            T_cam = T_flange @ T_flange_camera
            if not np.allclose(T_cam, T_cams[i], atol=1e-9):
                raise SimError("IK and FK disagree on the camera pose")  # a kinematics bug
            return T_cam, T_flange, q
    raise SimError(
        f"no reachable{' collision-free' if check is not None else ''} camera pose at "
        f"{distance_m:.2f} m from target {np.round(target_base, 3)}",
        field="look_at",
    )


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

    The robot's configuration is collision-free (exact FCL test of arm + tool against
    itself, the part and the obstacles, see :class:`ConfigurationCheck`).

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
    T_base_camera, T_base_flange, q = station_configuration(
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
        ``(T_base_camera, T_base_flange, q)``, see :func:`reachable_camera_pose`.
    """
    from backend.robot import load_tool_calibration

    k = station
    cal = load_tool_calibration(tool)
    if look_at is None:
        target, normal = default_target(world, k)
    else:
        target = np.asarray(look_at, dtype=np.float64)
        p, n = surface_near(world, k, target)
        if np.linalg.norm(p - target) > 0.05:  # not on the part: look from the base's side
            n = -target / np.linalg.norm(target)
    dist = world.scene.stations[k].distance if distance is None else float(distance)
    check = ConfigurationCheck(collision_environment(world, k), tool=tool)
    return reachable_camera_pose(
        target, normal if look_at is None else n, dist, cal.T_flange_camera, check=check
    )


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
    "project_points",
    "reachable_camera_pose",
    "read_capture",
    "station_configuration",
    "write_capture",
]
