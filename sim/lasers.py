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
from typing import Literal

import numpy as np

from backend.core.arrays import F64
from backend.core.transforms import invert_T
from backend.hardware import LaserReading
from backend.robot import ToolCalibration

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


__all__ = ["NOISE_BLOCK", "SimLaserArray", "cast_lasers", "laser_reading"]
