"""CSFA settings, their check against the tool, and the result of a run."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from backend.core.arrays import F64
from backend.robot import ToolCalibration

from .errors import CsfaInputError
from .geometry import voxel_width

StopReason = Literal["complete", "surface_lost", "max_points", "max_time", "cancelled"]


@dataclass(frozen=True)
class CsfaConfig:
    """Settings of a CSFA run.

    Attributes:
        spacing_m: Step λ between neighbouring points [m].
        kappa_max: Largest expected curvature κ_max [1/m] (Eq. 3.11b).
        voxel_m: Voxel width [m]; None: Eq. 3.11b of ``spacing_m`` and ``kappa_max``.
        standoff_m: Tcp height above the surface while measuring [m].
        reference: Gram–Schmidt reference direction (3,) in the base frame: the first
            tangent axis follows it, giving the raster's preferred direction.
        max_joint_step_rad: Joint-motion limit of one step [rad] (ch. 3.4.1).
        safe_height_m: Lift of the safe-point travel above the surface [m].
        lookahead: Open points (from the top of the stack) considered per choice.
        reads: Laser reads averaged per measurement (one per control period; on the
            move each read is placed by the tcp pose of its own period).
        measure_on_move: Measure while passing a neighbouring point (blended moves, the
            last ``reads`` control periods of the approach) instead of stopping there; a
            partial reading stops on the point and measures at rest.
        pass_speed_m_s: Tcp speed [m/s] while passing a point measured on the move.
        pass_brake_s: No joint passes a point faster than it brakes to rest in this time
            [s] at its acceleration limit (bounds the cost of a turn).
        blend_max_step: Moves longer than this many spacings arrive at rest.
        lost_after: Failed visits in a row after which the last found point is re-read;
            if the lasers see nothing there either, the surface is lost.
        fit_radius_m: Hits within this radius of a point fit its quadric [m]; None:
            spacing + laser radius.
        max_points: Stop after this many points.
        max_sim_time_s: Stop after this much simulated time [s].
    """

    spacing_m: float = 0.03
    kappa_max: float = 3.5
    voxel_m: float | None = None
    standoff_m: float = 0.001
    reference: tuple[float, float, float] = (1.0, 0.0, 0.0)
    max_joint_step_rad: float = 0.35
    safe_height_m: float = 0.10
    lookahead: int = 48
    reads: int = 3
    measure_on_move: bool = True
    pass_speed_m_s: float = 0.25
    pass_brake_s: float = 0.15
    blend_max_step: float = 1.5
    lost_after: int = 8
    fit_radius_m: float | None = None
    max_points: int = 20000
    max_sim_time_s: float = 3600.0


@dataclass
class CsfaResult:
    """What a run found (base frame).

    Attributes:
        p: Surface points (N, 3) [m].
        n: Outward normals (N, 3).
        t: Simulated (controller) times of the measurements (N,) [s].
        hits: The three laser hits of each point (N, 3, 3) [m].
        q: Configuration at each measurement (N, 6) [rad].
        stopped_because: Why the fill ended.
        sim_time_s: Controller time at the end [s].
        voxel_m: Voxel width used [m].
        spacing_m: Step λ [m].
        failed: Visits without a full laser reading.
        unreachable: Open points dropped for want of an admissible configuration.
        safe_moves: Steps travelled through a safe point.
    """

    p: F64
    n: F64
    t: F64
    hits: F64
    q: F64
    stopped_because: StopReason
    sim_time_s: float
    voxel_m: float
    spacing_m: float
    failed: int = 0
    unreachable: int = 0
    safe_moves: int = 0


def laser_radius(tool: ToolCalibration) -> float:
    """Largest distance [m] of a beam's contact-plane point from the tool axis."""
    T_tcp_laser = np.linalg.inv(tool.T_flange_tcp)[None] @ tool.T_flange_laser
    return float(np.max(np.linalg.norm(T_tcp_laser[:, :2, 3], axis=1)))


def validate(cfg: CsfaConfig, tool: ToolCalibration) -> float:
    """Check a configuration against the tool; return the voxel width [m].

    Raises:
        CsfaInputError: For a spacing below the tool's footprint, a stand-off outside the
            lasers' window or a bad κ_max / voxel.
    """
    footprint = float(min(tool.probe_face_size))
    if cfg.spacing_m < footprint:
        raise CsfaInputError(
            f"spacing must be >= {footprint} m (the tool's footprint on the part, the "
            f"probe face), got {cfg.spacing_m}",
            field="spacing",
        )
    if cfg.spacing_m > 0.2:
        raise CsfaInputError(f"spacing must be <= 0.2 m, got {cfg.spacing_m}", field="spacing")
    if not -tool.laser_range_tolerance < cfg.standoff_m < tool.laser_range_tolerance:
        raise CsfaInputError(
            f"standoff must lie inside the lasers' window, |standoff| < "
            f"{tool.laser_range_tolerance} m, got {cfg.standoff_m}",
            field="standoff",
        )
    w = voxel_width(cfg.spacing_m, cfg.kappa_max) if cfg.voxel_m is None else cfg.voxel_m
    if not 0 < w <= cfg.spacing_m:
        raise CsfaInputError(f"voxel must be in (0, spacing], got {w}", field="voxel")
    return float(w)
