"""Three Panasonic HG-C1030 laser distance sensors on the tool, ray cast against the world.

Each beam leaves its ``laser_i`` origin along +z (poses from the tool calibration).
The sensor measures 30 mm ± 5 mm: outside that window it returns nothing (NaN);
inside, the true range plus N(0, σ) with σ ≈ 10 µm. The reading's points are
``o_i + d_i·z_i`` in the tcp frame (beam origin ``o_i`` and direction ``z_i`` there).

:func:`cast_lasers` is one read at a given flange pose; :class:`SimLaserArray` reads on a
live pose (the cell's ``backend.hardware.LaserArray``) with the same model, vectorised:
the beams are fixed in the pose's frame, so one read is one matrix product and one ray
cast on a reused :class:`sim.world.RayBatch`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Literal

import numpy as np

from backend.core.arrays import F64
from backend.core.transforms import invert_T, make_T, so3_exp
from backend.hardware import LaserReading
from backend.robot import ToolCalibration, fk, ik_flange

from .errors import SimError
from .world import World

NOISE_BLOCK = 512
"""Reads whose range noise :class:`SimLaserArray` draws at once."""


def laser_reading(
    t_m: F64, noise_m: F64, o_tcp: F64, z_tcp: F64, *, range_m: float, tolerance_m: float
) -> LaserReading:
    """The sensor's answer for true ranges along its beams.

    Args:
        t_m: True hit distance (L,) along each beam [m]; inf on a miss.
        noise_m: Range noise (L,) to add [m].
        o_tcp: Beam origins (L, 3) in the tcp frame [m].
        z_tcp: Unit beam directions (L, 3) in the tcp frame.
        range_m: Centre of the measuring window [m].
        tolerance_m: Half-width of the window [m].

    Returns:
        Distances (L,) [m] and points (L, 3) [m, tcp frame], NaN outside the window.
    """
    d = t_m + noise_m
    d[np.abs(t_m - range_m) > tolerance_m] = np.nan  # also a miss (inf)
    return LaserReading(distances_m=d, points_tcp=o_tcp + z_tcp * d[:, None])


def cast_lasers(
    world: World,
    T_cell_flange: F64,
    T_flange_laser: F64,
    T_flange_tcp: F64,
    rng: np.random.Generator,
    *,
    range_m: float = 0.030,
    tolerance_m: float = 0.005,
    accuracy_m: float = 1e-5,
) -> LaserReading:
    """Read the lasers at one flange pose.

    Args:
        world: The built scene.
        T_cell_flange: Flange pose (4, 4) in the cell frame.
        T_flange_laser: Laser frames (L, 4, 4) on the flange; beams along +z.
        T_flange_tcp: Tool centre point (4, 4) on the flange (the frame of ``points_tcp``).
        rng: Noise source (one normal per beam).
        range_m: Centre of the measuring window [m].
        tolerance_m: Half-width of the window [m].
        accuracy_m: 1σ range noise [m].
    """
    T_f_l = np.asarray(T_flange_laser, dtype=np.float64)
    T_cell_laser = T_cell_flange[None] @ T_f_l
    hits = world.cast(T_cell_laser[:, :3, 3], T_cell_laser[:, :3, 2])
    T_tcp_laser = invert_T(T_flange_tcp)[None] @ T_f_l
    return laser_reading(
        hits.t,
        rng.normal(0.0, accuracy_m, len(hits.t)),
        T_tcp_laser[:, :3, 3],
        T_tcp_laser[:, :3, 2],
        range_m=range_m,
        tolerance_m=tolerance_m,
    )


def true_laser_tool(
    tool: ToolCalibration,
    rng: np.random.Generator,
    *,
    mount_m: float = 0.002,
    mount_rad: float = float(np.radians(0.7)),
    tcp_m: float = 0.002,
) -> ToolCalibration:
    """The tool with its lasers and tcp where they really are.

    Each laser frame is the nominal one moved by ``mount_m`` [m] in a random direction and
    turned by ``mount_rad`` [rad] about a random axis (:func:`sim.camera.perturbed_mount`);
    the tcp moves along its axis by ±``tcp_m`` [m] (a probe a little longer or shorter
    than drawn; a flat face on a plane cannot show a lateral offset, so none is drawn). Give the result to
    :class:`SimLaserArray` / :func:`cast_lasers` while the backend keeps the nominal
    calibration; the laser calibration should then recover these mounts.
    """
    from .camera import perturbed_mount

    lasers = np.stack(
        [perturbed_mount(T, rng, mount_m=mount_m, mount_rad=mount_rad) for T in tool.T_flange_laser]
    )
    tcp = np.array(tool.T_flange_tcp, dtype=np.float64)
    tcp[:3, 3] += rng.choice([-1.0, 1.0]) * tcp_m * tcp[:3, 2]
    lasers.flags.writeable = False
    tcp.flags.writeable = False
    return replace(tool, T_flange_laser=lasers, T_flange_tcp=tcp)


def surface_point(world: World, station: int, p_part: F64) -> tuple[F64, F64]:
    """Point (3,) and unit outward normal (3,) of the part's surface in the station's base
    frame, found by a ray cast down the part's z axis onto ``p_part`` (3,) [m]."""
    T_cell_part = world.T_cell_part
    above = np.asarray(p_part, dtype=np.float64) + np.array([0.0, 0.0, 0.5])
    o = T_cell_part[:3, :3] @ above + T_cell_part[:3, 3]
    d = -T_cell_part[:3, 2]
    hits = world.cast(o[None], d[None])
    if not np.isfinite(hits.t[0]):
        raise SimError(f"no part surface under {list(p_part)} (part frame)", field="plane")
    n = hits.normal_cell[0] * (-1.0 if hits.normal_cell[0] @ d > 0 else 1.0)
    T = world.T_base_cell(station)
    return T[:3, :3] @ (o + d * hits.t[0]) + T[:3, 3], T[:3, :3] @ n


def _down(n_base: F64, yaw: float) -> F64:
    """Flange rotation (3, 3) with the tool axis into the plane, turned by ``yaw`` about it."""
    z = -np.asarray(n_base, dtype=np.float64)
    x = np.cross([0.0, 1.0, 0.0] if abs(z[1]) < 0.9 else [1.0, 0.0, 0.0], z)
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z], axis=1)
    return np.asarray(R @ so3_exp([0.0, 0.0, yaw]), dtype=np.float64)


def _reachable(T_base_flange: F64) -> F64 | None:
    """``fk(q)`` (4, 4) of the first IK solution of a flange pose, None if unreachable."""
    ik = ik_flange(T_base_flange)
    valid = np.flatnonzero(ik.valid[0])
    return None if len(valid) == 0 else np.asarray(fk(ik.q[0, valid[0]])[0])


def laser_plane_poses(
    tool: ToolCalibration,
    p_base: F64,
    n_base: F64,
    rng: np.random.Generator,
    *,
    per_laser: int = 60,
    tilt_deg: tuple[float, float] = (25.0, 45.0),
    lateral_m: float = 0.15,
    clearance_m: float = 0.004,
) -> F64:
    """Flange poses (N, 4, 4) that show the lasers a plane for :func:`calibrate_lasers`.

    For each beam in turn: the tool axis into the plane, turned about it at random, tilted
    by ``tilt_deg`` about a random axis, and moved so that the beam (on the *nominal*
    calibration, the only one the robot knows) reads near one end of its window (30–60 % of the tolerance from the centre, alternately; the true mount may be a few mm off), the probe
    face's corners at least ``clearance_m`` off the plane; poses the arm cannot reach are
    drawn again. The poses are ``fk`` of their IK solution.
    """
    n = np.asarray(n_base, dtype=np.float64)
    T_l = np.asarray(tool.T_flange_laser)
    hx, hy = 0.5 * np.asarray(tool.probe_face_size)
    face = np.array([[sx * hx, sy * hy, 0.0, 1.0] for sx in (-1, 1) for sy in (-1, 1)])
    corners = face @ np.asarray(tool.T_flange_tcp).T
    out: list[F64] = []
    for i in range(len(T_l)):
        got = draws = 0
        while got < per_laser:
            draws += 1
            if draws > 100 * per_laser:
                raise SimError(
                    f"no pose shows laser {i} the plane with {clearance_m * 1e3:g} mm "
                    f"clearance at {tilt_deg} deg tilt within reach",
                    field="tilt_deg",
                )
            axis = np.cross(n, rng.normal(size=3))
            tilt = np.radians(rng.uniform(*tilt_deg))
            R = so3_exp(axis / np.linalg.norm(axis) * tilt) @ _down(n, rng.uniform(-np.pi, np.pi))
            o, d = R @ T_l[i, :3, 3], R @ T_l[i, :3, 2]
            # the ends of the window: the longest lever along the beam for its direction
            r = tool.laser_range + (-1) ** got * rng.uniform(0.3, 0.6) * tool.laser_range_tolerance
            lateral = np.cross(n, rng.normal(size=3))
            lateral *= rng.uniform(0, lateral_m) / np.linalg.norm(lateral)
            # flange t = p + lateral + s·n with n·(o + d·r + t − p) = 0
            s = -float(n @ (o + d * r))
            t = np.asarray(p_base) + lateral + s * n
            if ((corners[:, :3] @ R.T + t - p_base) @ n).min() < clearance_m:
                continue
            T = _reachable(make_T(R, t))
            if T is not None:
                out.append(T)
                got += 1
    return np.stack(out)


def flush_contact_poses(
    tool: ToolCalibration,
    p_base: F64,
    n_base: F64,
    rng: np.random.Generator,
    *,
    count: int = 6,
    lateral_m: float = 0.05,
    compression_sd_m: float = 2e-5,
) -> F64:
    """Flange poses (count, 4, 4) with the probe face flat on the plane at the nominal force.

    What the force controller settles to: the face flush (tool axis along −n), turned about
    the axis at random, its ``tool`` (true) tcp on the plane within the spring's
    compression scatter ``compression_sd_m`` [m] (±0.2 N at 10 kN/m).
    """
    n = np.asarray(n_base, dtype=np.float64)
    p_tcp = np.asarray(tool.T_flange_tcp)[:3, 3]
    out: list[F64] = []
    while len(out) < count:
        R = _down(n, rng.uniform(-np.pi, np.pi))
        lateral = np.cross(n, rng.normal(size=3))
        lateral *= rng.uniform(0, lateral_m) / np.linalg.norm(lateral)
        q = np.asarray(p_base) + lateral + rng.normal(0.0, compression_sd_m) * n
        T = _reachable(make_T(R, q - R @ p_tcp))
        if T is not None:
            out.append(T)
    return np.stack(out)


class SimLaserArray:
    """The tool's lasers on a live pose (implements :class:`backend.hardware.LaserArray`).

    The range noise is drawn :data:`NOISE_BLOCK` reads at a time: the same stream as one
    normal per beam per read, far cheaper (``rng`` advances by a block at once).

    Args:
        world: The built scene.
        station: Station whose base frame ``pose`` refers to.
        tool: Tool calibration: laser frames, tcp, the laser window and accuracy.
        pose: Callable returning the current pose (4, 4) of ``frame`` in the base frame.
        rng: Noise source.
        frame: Which tool frame ``pose`` returns: ``"flange"`` (``T_base_flange``) or
            ``"tcp"`` (``T_base_tcp``, e.g. ``SimRobot.pose_fn("tcp")``).
        nominal: The calibration the backend holds, where ``tool`` is the true one
            (:func:`true_laser_tool`): the beams are cast from ``tool``'s mounts but the
            reading's ``points_tcp`` are placed with ``nominal``'s, as a real cell's
            software does. With ``frame="tcp"`` the pose is ``tool``'s (true) tcp.
    """

    def __init__(
        self,
        world: World,
        station: int,
        tool: ToolCalibration,
        pose: Callable[[], F64],
        rng: np.random.Generator,
        *,
        frame: Literal["flange", "tcp"] = "flange",
        nominal: ToolCalibration | None = None,
    ) -> None:
        self.world = world
        self.station = station
        self.pose = pose
        self.rng = rng
        T_flange_laser = np.asarray(tool.T_flange_laser, dtype=np.float64)
        T_tcp_laser = invert_T(tool.T_flange_tcp)[None] @ T_flange_laser
        T_pose_laser = T_flange_laser if frame == "flange" else T_tcp_laser
        self._o_pose = np.ascontiguousarray(T_pose_laser[:, :3, 3])
        self._z_pose = np.ascontiguousarray(T_pose_laser[:, :3, 2])
        if nominal is not None:
            T_tcp_laser = invert_T(nominal.T_flange_tcp)[None] @ np.asarray(nominal.T_flange_laser)
        self._o_tcp = np.ascontiguousarray(T_tcp_laser[:, :3, 3])
        self._z_tcp = np.ascontiguousarray(T_tcp_laser[:, :3, 2])
        self._T_cell_base = world.T_cell_base[station]
        self.range_m = float(tool.laser_range)
        self.tolerance_m = float(tool.laser_range_tolerance)
        self.accuracy_m = float(tool.laser_accuracy)
        self._rays = world.ray_batch(len(self._o_tcp))
        self._noise = np.zeros((0, len(self._o_tcp)))
        self._next = 0

    def read(self) -> LaserReading:
        """Distances (L,) [m] and points (L, 3) [m, tcp frame] now; NaN outside the window."""
        T = self._T_cell_base @ self.pose()
        R, p = T[:3, :3], T[:3, 3]
        t = self._rays.distances(self._o_pose @ R.T + p, self._z_pose @ R.T)
        if self._next == len(self._noise):
            self._noise = self.rng.normal(0.0, self.accuracy_m, (NOISE_BLOCK, len(t)))
            self._next = 0
        noise = self._noise[self._next]
        self._next += 1
        return laser_reading(
            t, noise, self._o_tcp, self._z_tcp, range_m=self.range_m, tolerance_m=self.tolerance_m
        )


__all__ = [
    "NOISE_BLOCK",
    "SimLaserArray",
    "cast_lasers",
    "flush_contact_poses",
    "laser_plane_poses",
    "laser_reading",
    "surface_point",
    "true_laser_tool",
]
