"""The simulated Intel RealSense D415 on the tool: ray-cast RGB-D with the D415's error model.

Depth is rendered from the colour camera's optical centre (a D415 stream aligned
to colour) by one Open3D ray per pixel. Errors, all drawn from the
``np.random.Generator`` passed in:

- ``stereo`` model: σ_z = Z²·s / (f·B) (RealSense depth RMS formula; s the subpixel
  accuracy, f = fx in px, B the 55 mm baseline): 0.36 mm at 0.5 m, 1.45 mm at 1 m.
- ``radial`` model (thesis Eq. 5.2): the point moves along its ray by N(0, σ‖P‖).
- dropped pixels (depth 0): outside 0.3–3 m, incidence beyond ``grazing_deg``, the
  stereo shadow (points the second imager 55 mm to the right cannot see), depth
  discontinuities, and glare on specular surfaces (near-normal view), plus random
  loss and extra noise elsewhere on them.

Colour is albedo × (ambient + Lambert from a headlight and an overhead light)
plus Gaussian noise.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import lru_cache
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from backend.core.arrays import F64
from backend.core.transforms import look_at, make_T
from backend.hardware import CameraIntrinsics, RGBDFrame
from backend.robot import ToolCalibration

from .errors import SimError
from .scene import Scene
from .world import World, affine


@dataclass(frozen=True)
class D415Spec:
    """Sensor constants and error-model settings.

    Attributes:
        width, height: Image size [px].
        hfov_deg: Horizontal field of view [deg] (fx = (W/2) / tan(HFOV/2) ≈ 1004.6 px).
        baseline_m: Stereo baseline [m].
        subpixel: Stereo subpixel accuracy s [px] (``stereo`` model).
        noise_model: ``"stereo"`` or ``"radial"``.
        radial_sigma: σ of Eq. 5.2 [m of error per m of range] (``radial`` model).
        min_range_m, max_range_m: Valid depth interval [m].
        grazing_deg: Pixels seen at a larger incidence angle are dropped [deg].
        discontinuity_rel: A pixel whose 4-neighbour depth differs by more than this
            fraction of its depth is dropped.
        glare_deg: On specular surfaces, pixels seen within this angle of the normal are
            dropped (the emitter's mirror image saturates both imagers) [deg].
        specular_loss: Probability of losing any other specular pixel.
        specular_noise_gain: Noise multiplier on the specular pixels that remain.
        rgb_noise: Std of the colour noise [fraction of full scale].
    """

    width: int = 1280
    height: int = 720
    hfov_deg: float = 65.0
    baseline_m: float = 0.055
    subpixel: float = 0.08
    noise_model: Literal["stereo", "radial"] = "stereo"
    radial_sigma: float = 0.001
    min_range_m: float = 0.3
    max_range_m: float = 3.0
    grazing_deg: float = 78.0
    discontinuity_rel: float = 0.03
    glare_deg: float = 25.0
    specular_loss: float = 0.3
    specular_noise_gain: float = 8.0
    rgb_noise: float = 1.5 / 255.0

    @property
    def fx(self) -> float:
        """Focal length [px]."""
        return 0.5 * self.width / float(np.tan(np.radians(0.5 * self.hfov_deg)))

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """Pinhole intrinsics (square pixels, centred principal point)."""
        K = np.array(
            [
                [self.fx, 0.0, 0.5 * (self.width - 1)],
                [0.0, self.fx, 0.5 * (self.height - 1)],
                [0.0, 0.0, 1.0],
            ]
        )
        return CameraIntrinsics(self.width, self.height, K)

    def depth_sigma(self, z: F64) -> F64:
        """Model std of the depth error (N,) [m] at depths z (N,) [m] on a frontal target."""
        if self.noise_model == "stereo":
            return z**2 * self.subpixel / (self.fx * self.baseline_m)
        return self.radial_sigma * z


@lru_cache(maxsize=4)
def _pixel_rays(width: int, height: int, fx: float) -> F64:
    cx, cy = 0.5 * (width - 1), 0.5 * (height - 1)
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    d = np.stack([(u - cx) / fx, (v - cy) / fx, np.ones_like(u, dtype=np.float64)], axis=-1)
    d = d.reshape(-1, 3)
    return np.asarray(d / np.linalg.norm(d, axis=1, keepdims=True), dtype=np.float64)


_OVERHEAD_LIGHT = np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0])


def render_rgbd(
    world: World,
    T_cell_camera: F64,
    rng: np.random.Generator,
    spec: D415Spec = D415Spec(),
    *,
    include_part: bool = True,
) -> tuple[NDArray[np.uint8], NDArray[np.float32]]:
    """Render one aligned colour + depth frame.

    Args:
        world: The built scene.
        T_cell_camera: Optical camera pose (4, 4) in the cell frame.
        rng: Noise source.
        spec: Sensor settings.
        include_part: False renders the empty cell.

    Returns:
        ``(rgb (H, W, 3) uint8, depth (H, W) float32 [m], 0 = no data)``.
    """
    H, W = spec.height, spec.width
    d_cam = _pixel_rays(W, H, spec.fx)
    R, o = T_cell_camera[:3, :3], T_cell_camera[:3, 3]
    # float32 where a megapixel of temporaries would otherwise dominate the frame time.
    d_cell = affine(make_T(R, np.zeros(3)), d_cam).astype(np.float32)
    hits = world.cast(
        np.broadcast_to(o.astype(np.float32), d_cell.shape), d_cell, include_part=include_part
    )
    hit = hits.geometry >= 0
    t = np.where(hit, hits.t, 0.0)
    facing = np.einsum("ij,ij->i", hits.normal_cell, d_cell)
    cos_inc = np.abs(facing)
    z_true = t * d_cam[:, 2]

    # Colour: albedo × (ambient + headlight Lambert + overhead light) + noise.
    albedo = np.full((len(t), 3), 0.08, dtype=np.float32)
    spec_mask = np.zeros(len(t), dtype=bool)
    idx = np.flatnonzero(hit)
    p_hit = o + d_cell[idx] * t[idx, None]
    albedo[idx], spec_mask[idx] = world.surface_properties(p_hit, hits.geometry[idx])
    nc, L = hits.normal_cell, _OVERHEAD_LIGHT
    overhead = np.clip(
        -np.sign(facing) * (nc[:, 0] * L[0] + nc[:, 1] * L[1] + nc[:, 2] * L[2]), 0, None
    )
    shade = np.where(hit, 0.3 + 0.5 * cos_inc + 0.25 * overhead, 1.0).astype(np.float32)
    rgb_f = albedo * shade[:, None]
    rgb_f += np.float32(spec.rgb_noise) * rng.standard_normal(albedo.shape, dtype=np.float32)
    rgb_f *= np.float32(255.0)
    rgb = np.clip(np.rint(rgb_f), 0, 255).astype(np.uint8).reshape(H, W, 3)

    # Depth noise.
    gain = np.where(spec_mask, spec.specular_noise_gain, 1.0)
    if spec.noise_model == "stereo":
        sigma = z_true**2 * spec.subpixel / (spec.fx * spec.baseline_m)
        z = z_true + gain * sigma * rng.standard_normal(len(t))
    else:
        r = t * (1.0 + gain * spec.radial_sigma * rng.standard_normal(len(t)))
        z = r * d_cam[:, 2]

    valid = hit & (z_true >= spec.min_range_m) & (z_true <= spec.max_range_m)
    valid &= cos_inc >= np.cos(np.radians(spec.grazing_deg))
    glare = spec_mask & (cos_inc > np.cos(np.radians(spec.glare_deg)))
    valid &= ~glare & ~(spec_mask & (rng.random(len(t)) < spec.specular_loss))

    zt = np.where(hit, z_true, np.inf).reshape(H, W)
    valid = valid.reshape(H, W) & ~_discontinuity(zt, spec.discontinuity_rel)
    valid &= ~_stereo_shadow(zt, spec.fx * spec.baseline_m)
    depth = np.where(valid, z.reshape(H, W), 0.0).astype(np.float32)
    return rgb, depth


def _discontinuity(z: F64, rel: float) -> NDArray[np.bool_]:
    """(H, W) True where a 4-neighbour's depth jumps by more than ``rel`` × depth."""
    out = np.zeros(z.shape, dtype=bool)
    with np.errstate(invalid="ignore"):
        dv = np.abs(np.diff(z, axis=0)) > rel * np.minimum(z[1:], z[:-1])
        dh = np.abs(np.diff(z, axis=1)) > rel * np.minimum(z[:, 1:], z[:, :-1])
    out[1:] |= dv
    out[:-1] |= dv
    out[:, 1:] |= dh
    out[:, :-1] |= dh
    return out


def _stereo_shadow(z: F64, fB: float) -> NDArray[np.bool_]:
    """(H, W) True where the right imager (baseline along +x) cannot see the point.

    Pixel i appears at column x_i − d_i in the right image (d = f·B / Z). A pixel j to
    its right that lands at or left of that column is nearer and hides it.
    """
    W = z.shape[1]
    disp = np.where(np.isfinite(z), fB / z, 0.0)
    r = np.arange(W)[None, :] - disp
    suffix_min = np.minimum.accumulate(r[:, ::-1], axis=1)[:, ::-1]
    nxt = np.full_like(r, np.inf)
    nxt[:, :-1] = suffix_min[:, 1:]
    return r > nxt + 0.5


class SimCamera:
    """A D415 on the robot tool (implements :class:`backend.hardware.Camera`).

    Args:
        world: The built scene.
        station: Index of the robot base station the poses refer to.
        T_flange_camera: Optical frame on the flange (4, 4), from the tool calibration.
        flange_pose: Callable returning the current ``T_base_flange`` (4, 4).
        rng: Noise source.
        spec: Sensor settings; defaults to the scene's camera section.
    """

    def __init__(
        self,
        world: World,
        station: int,
        T_flange_camera: F64,
        flange_pose: Callable[[], F64],
        rng: np.random.Generator,
        spec: D415Spec | None = None,
    ) -> None:
        self.world = world
        self.station = station
        self.T_flange_camera = np.asarray(T_flange_camera, dtype=np.float64)
        self.flange_pose = flange_pose
        self.rng = rng
        self.spec = spec if spec is not None else spec_from_scene(world)

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self.spec.intrinsics

    def capture(self) -> RGBDFrame:
        T_base_camera = np.asarray(self.flange_pose(), dtype=np.float64) @ self.T_flange_camera
        return capture_frame(self.world, self.station, T_base_camera, self.rng, self.spec)


def capture_frame(
    world: World,
    station: int,
    T_base_camera: F64,
    rng: np.random.Generator,
    spec: D415Spec,
    *,
    include_part: bool = True,
) -> RGBDFrame:
    """Render a frame from a camera pose (4, 4) in station ``station``'s base frame."""
    T_cell_camera = world.T_cell_base[station] @ T_base_camera
    rgb, depth = render_rgbd(world, T_cell_camera, rng, spec, include_part=include_part)
    return RGBDFrame(rgb, depth, spec.intrinsics, np.asarray(T_base_camera, dtype=np.float64))


def spec_from_scene(world: World) -> D415Spec:
    """Sensor settings with the noise model of the world's scene."""
    c = world.scene.camera
    return D415Spec(subpixel=c.subpixel, noise_model=c.noise_model, radial_sigma=c.radial_sigma)


def perturbed_mount(
    T_flange_frame: F64, rng: np.random.Generator, *, mount_m: float, mount_rad: float
) -> F64:
    """A true mount (4, 4) off a nominal one by ``mount_m`` [m] in a random direction and
    ``mount_rad`` [rad] about a random axis (the offset applied in the mount's own frame)."""
    from backend.core.transforms import so3_exp

    t, w = rng.normal(size=3), rng.normal(size=3)
    offset = make_T(so3_exp(w / np.linalg.norm(w) * mount_rad), t / np.linalg.norm(t) * mount_m)
    return np.asarray(T_flange_frame, dtype=np.float64) @ offset


def true_camera_tool(
    tool: ToolCalibration,
    rng: np.random.Generator,
    *,
    mount_m: float = 0.003,
    mount_rad: float = float(np.radians(0.7)),
) -> ToolCalibration:
    """The tool with its camera where it really is: the nominal mount perturbed by
    :func:`perturbed_mount` (defaults: 3 mm and 0.7°, a bracket bolted on without a jig).

    Give the result to :class:`SimCamera` (its ``T_flange_camera``) while the backend keeps
    the nominal calibration; the hand-eye calibration should then recover this mount.
    """
    T = perturbed_mount(tool.T_flange_camera, rng, mount_m=mount_m, mount_rad=mount_rad)
    T.flags.writeable = False
    return replace(tool, T_flange_camera=T)


def board_scene(
    scene: Scene,
    centre_part: F64,
    *,
    grid: tuple[int, int] = (3, 2),
    pitch_m: float = 0.1,
    size_m: float = 0.08,
) -> Scene:
    """The scene with its codes replaced by a calibration board: a ``grid`` of QR codes
    ``cal:ij`` of side ``size_m`` [m], ``pitch_m`` [m] apart, centred at ``centre_part``
    (3,) on the part's surface (part frame; a flat part such as ``cfrp_plate``)."""
    from .scene import MarkerModel

    c = np.asarray(centre_part, dtype=np.float64)
    nx, ny = grid
    markers = [
        MarkerModel(
            payload=f"cal:{i}{j}",
            at=(
                float(c[0] + pitch_m * (i - 0.5 * (nx - 1))),
                float(c[1] + pitch_m * (j - 0.5 * (ny - 1))),
                float(c[2]),
            ),
            size=size_m,
        )
        for i in range(nx)
        for j in range(ny)
    ]
    return scene.model_copy(update={"markers": markers})


def board_view_poses(
    world: World,
    station: int,
    T_flange_camera: F64,
    centre_part: F64,
    rng: np.random.Generator,
    *,
    count: int = 8,
    tilt_deg: tuple[float, float] = (8.0, 28.0),
    distance_m: tuple[float, float] = (0.42, 0.55),
    roll_deg: float = 40.0,
) -> F64:
    """Flange poses (count, 4, 4), ``fk`` of their IK solution, that aim the camera (on the
    mount ``T_flange_camera`` the robot knows) at a board centred at ``centre_part``.

    Each view looks at the centre (±2 cm) from ``distance_m``, tilted from the part's
    normal by ``tilt_deg`` toward a random azimuth and rolled by up to ±``roll_deg``;
    unreachable views are drawn again.
    """
    from backend.core.transforms import invert_T
    from backend.robot import fk, ik_flange

    T_base_part = world.T_base_cell(station) @ world.T_cell_part
    R_bp = T_base_part[:3, :3]
    centre = R_bp @ np.asarray(centre_part, dtype=np.float64) + T_base_part[:3, 3]
    out: list[F64] = []
    for _ in range(200 * count):
        if len(out) == count:
            break
        tilt = np.radians(rng.uniform(*tilt_deg))
        az = rng.uniform(0, 2 * np.pi)
        d = np.array([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)])
        eye = centre + rng.uniform(*distance_m) * (R_bp @ d)
        roll = np.radians(rng.uniform(-roll_deg, roll_deg))
        up = R_bp @ np.array([np.cos(roll), np.sin(roll), 0.0])
        T_bc = look_at(eye, centre + rng.normal(0, 0.02, 3), up)
        ik = ik_flange(T_bc @ invert_T(T_flange_camera))
        valid = np.flatnonzero(ik.valid[0])
        if len(valid):
            out.append(fk(ik.q[0, valid[0]])[0])
    if len(out) < count:
        raise SimError(f"only {len(out)} of {count} board views are reachable", field="board")
    return np.stack(out)


def camera_pose_looking_at(
    target_base: F64, normal_base: F64, distance_m: float, *, up_base: F64 | None = None
) -> F64:
    """``T_base_camera`` (4, 4) at ``distance_m`` along a normal, looking at the target."""
    eye = np.asarray(target_base) + distance_m * np.asarray(normal_base)
    up = np.array([0.0, 0.0, 1.0]) if up_base is None else up_base
    return look_at(eye, target_base, up)


__all__ = [
    "D415Spec",
    "SimCamera",
    "board_scene",
    "board_view_poses",
    "camera_pose_looking_at",
    "capture_frame",
    "perturbed_mount",
    "render_rgbd",
    "spec_from_scene",
    "true_camera_tool",
]
