"""Three Panasonic HG-C1030 laser distance sensors on the tool, ray cast against the world.

Each beam leaves its ``laser_i`` origin along +z (poses from the tool calibration).
The sensor measures 30 mm ± 5 mm: outside that window it returns nothing (NaN);
inside, the true range plus N(0, σ) with σ ≈ 10 µm.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from backend.core.transforms import invert_T, transform_points
from backend.hardware import LaserReading

from .world import World

F64 = NDArray[np.float64]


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
        rng: Noise source.
        range_m: Centre of the measuring window [m].
        tolerance_m: Half-width of the window [m].
        accuracy_m: 1σ range noise [m].
    """
    T_cell_laser = T_cell_flange[None] @ np.asarray(T_flange_laser, dtype=np.float64)
    origins = T_cell_laser[:, :3, 3]
    dirs = T_cell_laser[:, :3, 2]
    hits = world.cast(origins, dirs)
    in_window = np.isfinite(hits.t) & (np.abs(hits.t - range_m) <= tolerance_m)
    d = np.where(in_window, hits.t + rng.normal(0.0, accuracy_m, len(hits.t)), np.nan)
    T_tcp_flange = invert_T(T_flange_tcp)
    T_tcp_laser = T_tcp_flange[None] @ np.asarray(T_flange_laser, dtype=np.float64)
    points = np.full((len(d), 3), np.nan)
    for i in np.flatnonzero(in_window):
        points[i] = transform_points(T_tcp_laser[i], np.array([[0.0, 0.0, d[i]]]))[0]
    return LaserReading(distances_m=d, points_tcp=points)


class SimLaserArray:
    """The tool's lasers (implements :class:`backend.hardware.LaserArray`).

    Args:
        world: The built scene.
        station: Station whose base frame ``flange_pose`` refers to.
        tool: Tool calibration (``backend.robot.ToolCalibration``): laser frames, tcp and
            the laser window and accuracy.
        flange_pose: Callable returning the current ``T_base_flange`` (4, 4).
        rng: Noise source.
    """

    def __init__(
        self,
        world: World,
        station: int,
        tool: object,
        flange_pose: Callable[[], F64],
        rng: np.random.Generator,
    ) -> None:
        self.world = world
        self.station = station
        self.T_flange_laser = np.asarray(tool.T_flange_laser, dtype=np.float64)  # type: ignore[attr-defined]
        self.T_flange_tcp = np.asarray(tool.T_flange_tcp, dtype=np.float64)  # type: ignore[attr-defined]
        self.range_m = float(tool.laser_range)  # type: ignore[attr-defined]
        self.tolerance_m = float(tool.laser_range_tolerance)  # type: ignore[attr-defined]
        self.accuracy_m = float(tool.laser_accuracy)  # type: ignore[attr-defined]
        self.flange_pose = flange_pose
        self.rng = rng

    def read(self) -> LaserReading:
        T_cell_flange = self.world.T_cell_base[self.station] @ self.flange_pose()
        return cast_lasers(
            self.world,
            T_cell_flange,
            self.T_flange_laser,
            self.T_flange_tcp,
            self.rng,
            range_m=self.range_m,
            tolerance_m=self.tolerance_m,
            accuracy_m=self.accuracy_m,
        )


__all__ = ["SimLaserArray", "cast_lasers"]
