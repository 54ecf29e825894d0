"""Station captures: the capture record, taking one in the simulated cell, its files.

:class:`Capture` is one RGB-D frame with its poses and (in simulation) the ground truth.
:func:`capture_station` poses the D415 where the robot can take it
(:func:`sim.station_pose.capture_motion`), renders the frame (:mod:`sim.camera`) and adds
the ground truth; :func:`collision_environment` is the exact (python-fcl) scene the
configuration is checked against. :func:`write_capture`/:func:`read_capture` store it in
the format of ``docs/capture-format.md`` (the format real-camera uploads use too).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from numpy.typing import NDArray
from pydantic import ValidationError

from backend.core.arrays import F64
from backend.core.transforms import invert_T, transform_points
from backend.formats import CameraDocument, first_error

from .camera import capture_frame, spec_from_scene
from .errors import SimError
from .scene import Scene, load_scene
from .station_pose import capture_motion, marker_center, nearest_rolls, shared_view
from .world import MarkerTruth, World, build_world

DEPTH_SCALE = 0.0001
"""Metres per unit of ``depth.png`` (RealSense's 100 µm unit)."""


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
        T_base_camera_true: The camera's true pose (4, 4) where the simulated mount differs
            from the nominal calibration (:class:`CaptureErrors`); None when it does not.
        depth_scale_factor: True ratio of the depth this camera reports to the true depth
            (1 + the capture's depth-scale bias).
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
    T_base_camera_true: F64 | None = None
    depth_scale_factor: float = 1.0

    @property
    def width(self) -> int:
        return int(self.rgb.shape[1])

    @property
    def height(self) -> int:
        return int(self.rgb.shape[0])


@dataclass(frozen=True)
class CaptureErrors:
    """Calibration errors of a simulated capture, which its consumers never see.

    Attributes:
        depth_scale_sigma: σ of the per-capture depth-scale bias (a D415's depth is off
            by a fraction of a percent, differently after each re-calibration and with
            temperature); the stored depth is the rendered one times ``1 + bias``.
        mount_m: Length of the offset of the tool's true camera mount from the nominal
            calibration [m], in a direction drawn once per scene (the camera seed).
        mount_rad: Angle of the mount's rotation offset [rad], about an axis drawn likewise.
    """

    depth_scale_sigma: float = 0.0
    mount_m: float = 0.0
    mount_rad: float = 0.0

    def mount_offset(self, seed: int) -> F64:
        """The true mount relative to the nominal one, ``inv(T_nominal) @ T_true`` (4, 4)."""
        from backend.core.transforms import so3_exp

        rng = np.random.default_rng([seed, 0x6D6F756E74])  # one draw per scene and tool
        t, w = rng.normal(size=3), rng.normal(size=3)
        T = np.eye(4)
        T[:3, :3] = so3_exp(w / np.linalg.norm(w) * self.mount_rad)
        T[:3, 3] = t / np.linalg.norm(t) * self.mount_m
        return T

    def depth_factor(self, rng: np.random.Generator) -> float:
        """``1 + bias`` of one capture."""
        return float(1.0 + self.depth_scale_sigma * rng.standard_normal())


EXACT = CaptureErrors()
"""No calibration error: the camera is where the nominal calibration says, depth exact in scale."""
REALISTIC = CaptureErrors(depth_scale_sigma=0.005, mount_m=0.001, mount_rad=float(np.radians(0.2)))
"""A D415 on a hand-eye calibration of ordinary quality: 0.5 % depth scale, 1 mm and 0.2°."""
CAPTURE_ERRORS = {"exact": EXACT, "realistic": REALISTIC}
"""Named error presets (CLI ``--errors``, job parameter ``errors``)."""


def _as_world(scene: Scene | World | str | Path) -> World:
    if isinstance(scene, World):
        return scene
    if isinstance(scene, Scene):
        return build_world(scene)
    return build_world(load_scene(scene))


def capture_station(
    scene: Scene | World | str | Path,
    station: int | str,
    *,
    look_at: F64 | None = None,
    distance: float | None = None,
    seed: int = 0,
    tool: str = "cw_probe",
    errors: CaptureErrors = EXACT,
    view_first: bool = False,
    views: Sequence[int] | None = None,
) -> Capture:
    """Take a simulated capture at a station.

    The robot starts at the station's home (:func:`sim.capture_path.free_home`) and
    moves to a collision-free capture configuration (exact FCL test of arm + tool
    against itself, the part and the obstacles, see
    :class:`sim.configuration_check.ConfigurationCheck`) along a checked joint path
    (:func:`sim.capture_path.joint_path_to`), kept as ``joint_path_to_capture``.

    Args:
        scene: A scene, a built world, or a scene name / file.
        station: Station index or name.
        look_at: Target (3,) in the station's base frame [m]; default: the station's view.
        distance: Camera stand-off [m]; default: the station's ``distance``.
        seed: Combined with the scene's camera seed for the noise.
        tool: Tool calibration name.
        errors: Calibration errors of the simulated camera (the capture keeps the nominal
            camera pose; the true one and the depth factor are its ground truth).
        view_first: Prefer the face-on, upright view of the target over a configuration
            nearer the home (:func:`sim.station_pose.reachable_camera_pose`).
        views: Only these views of the target (:func:`sim.station_pose.reachable_camera_pose`).
    """
    world = _as_world(scene)
    k = world.scene.station_index(station)
    T_base_camera, T_base_flange, q, path = capture_motion(
        world, k, look_at=look_at, distance=distance, tool=tool, view_first=view_first, views=views
    )
    rng = np.random.default_rng([world.scene.camera.seed, seed])
    spec = spec_from_scene(world)
    T_true = T_base_camera @ errors.mount_offset(world.scene.camera.seed)
    frame = capture_frame(world, k, T_true, rng, spec)
    factor = errors.depth_factor(np.random.default_rng([world.scene.camera.seed, seed, k, 0xB1A5]))
    depth = frame.depth_m if factor == 1.0 else (frame.depth_m * np.float32(factor))
    return Capture(
        rgb=frame.rgb,
        depth_m=depth,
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
        T_base_camera_true=None if errors.mount_m == errors.mount_rad == 0.0 else T_true,
        depth_scale_factor=factor,
    )


def capture_marker(
    scene: Scene | World | str | Path,
    station: int | str,
    payload: str,
    *,
    distance: float = 0.5,
    seed: int = 0,
    tool: str = "cw_probe",
    errors: CaptureErrors = EXACT,
    aim_sigma_m: float = 0.01,
    match_stations: Sequence[int | str] = (),
) -> Capture:
    """A capture that images one code face-on from ``distance`` (the thesis's linking shot).

    The view runs along the surface normal at the code's centre, upright, tilted or
    rolled only where that view is not reachable or not free (see
    :func:`sim.station_pose.reachable_camera_pose`). With ``match_stations`` (the other
    stations that image this code) the shot takes the first view that every one of those
    stations and this one reach (:func:`sim.station_pose.shared_view`): the camera then
    has the same orientation to the code from each, so the rotation error of the
    camera's mount calibration is the same in every shot and cancels from their links
    (a roll of 30° between two shots leaves about half of it). A cell aims at the code
    from where its work-area capture showed it, not from the truth: the aim point and
    the stand-off are off by a seeded ``aim_sigma_m`` (σ per axis [m]).

    Raises:
        SimError: If the scene has no such code, or no free view of it is reachable.
    """
    world = _as_world(scene)
    k = world.scene.station_index(station)
    aim = np.random.default_rng([world.scene.camera.seed, seed, k, 0xA1])
    centre = marker_center(world, k, payload) + aim.normal(scale=aim_sigma_m, size=3)
    stand_off = distance + float(aim.normal(scale=aim_sigma_m))
    others = {world.scene.station_index(s) for s in match_stations} - {k}
    view = None
    if others:
        stations = [k, *sorted(others)]
        view = shared_view(world, stations, payload, distance, tool, aim_sigma_m=aim_sigma_m)

    def shot(views: Sequence[int] | None) -> Capture:
        return capture_station(
            world,
            k,
            look_at=centre,
            distance=stand_off,
            seed=seed,
            tool=tool,
            errors=errors,
            view_first=True,
            views=views,
        )

    if view is not None:
        # the aim's offset can put the shared view out of reach here: then the face-on view
        # of the nearest roll, then the usual order
        for v in nearest_rolls(view):
            try:
                return shot([v])
            except SimError:
                continue
    return shot(None)


def collision_environment(world: World, station: int) -> list[Any]:
    """python-fcl objects of the part and every obstacle in station ``station``'s base frame."""
    from backend.planning import fcl_mesh

    return [fcl_mesh(m.vertices, m.faces) for m in world.scene_meshes_in_base(station)]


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
    camera = CameraDocument.model_validate(meta)  # the document every reader validates
    (out / "camera.json").write_text(
        json.dumps(camera.model_dump(mode="json", exclude_none=True), indent=2)
    )
    if capture.part_base is not None:
        capture.part_base.export(out / "truth" / "part_base.ply")
    markers = [
        {"payload": m.payload, "corners_base": m.corners_cell.tolist()}
        for m in capture.markers_base
    ]
    (out / "truth" / "markers.json").write_text(
        json.dumps({"frame": "base", "markers": markers}, indent=2)
    )
    T_true = (
        capture.T_base_camera if capture.T_base_camera_true is None else capture.T_base_camera_true
    )
    truth_camera = {
        "T_base_camera": T_true.tolist(),
        "depth_scale_factor": capture.depth_scale_factor,
    }
    (out / "truth" / "camera.json").write_text(json.dumps(truth_camera, indent=2))
    return out


def read_capture(in_dir: str | Path) -> Capture:
    """Read a capture written by :func:`write_capture` (truth files are optional)."""
    import cv2

    d = Path(in_dir)
    try:
        camera = CameraDocument.model_validate_json((d / "camera.json").read_bytes())
        bgr = cv2.imread(str(d / "rgb.png"), cv2.IMREAD_COLOR)
        depth = cv2.imread(str(d / "depth.png"), cv2.IMREAD_UNCHANGED)
    except OSError as exc:
        raise SimError(f"cannot read capture in {str(d)!r}: {exc}", field="capture") from None
    except ValidationError as exc:
        where, msg = first_error(exc)
        raise SimError(f"{str(d)!r}: camera.json.{where}: {msg}", field="capture") from None
    if camera.T_base_flange is None or camera.joint_positions is None:
        raise SimError(
            f"{str(d)!r}: a simulated capture's camera.json names T_base_flange and "
            "joint_positions",
            field="capture",
        )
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
    T_true, factor = None, 1.0
    if (d / "truth" / "camera.json").exists():
        tj = json.loads((d / "truth" / "camera.json").read_text())
        T_true = np.asarray(tj["T_base_camera"], dtype=np.float64)
        if np.array_equal(T_true, np.asarray(camera.T_base_camera, dtype=np.float64)):
            T_true = None  # the camera was where its calibration says
        factor = float(tj.get("depth_scale_factor", 1.0))
    scale = float(camera.depth_scale)
    path = camera.joint_path_to_capture
    return Capture(
        rgb=np.ascontiguousarray(bgr[:, :, ::-1]),
        depth_m=(depth.astype(np.float64) * scale).astype(np.float32),
        K=np.asarray(camera.K, dtype=np.float64),
        depth_scale=scale,
        T_base_camera=np.asarray(camera.T_base_camera, dtype=np.float64),
        T_base_flange=np.asarray(camera.T_base_flange, dtype=np.float64),
        joint_positions=np.asarray(camera.joint_positions, dtype=np.float64),
        scene=camera.scene or "",
        station=camera.station or 0,
        part_base=part,
        markers_base=markers,
        joint_path_to_capture=None if path is None else np.asarray(path, dtype=np.float64),
        T_base_camera_true=T_true,
        depth_scale_factor=factor,
    )


def project_points(K: F64, T_base_camera: F64, points_base: F64) -> F64:
    """Pixel coordinates (N, 2) of base-frame points (N, 3) (pinhole, no distortion)."""
    p = transform_points(invert_T(T_base_camera), points_base)
    uvw = p @ np.asarray(K).T
    return uvw[:, :2] / uvw[:, 2:3]


__all__ = [
    "CAPTURE_ERRORS",
    "DEPTH_SCALE",
    "EXACT",
    "REALISTIC",
    "Capture",
    "CaptureErrors",
    "capture_marker",
    "capture_station",
    "collision_environment",
    "marker_center",
    "project_points",
    "read_capture",
    "write_capture",
]
