"""The whole planning pipeline and the ``plan.json`` document (docs/plan-format.md).

capture → cloud → (locate) → region of interest → raster waypoints → collision model →
configuration-space pre-planning (Alg. 3 chains joined by transfers) → approach (line or
RRT-Connect) → plan, with the planned share of the region and the scan's estimated
duration.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable
from typing import Literal

import numpy as np

from backend.core.arrays import F64
from backend.perception import (
    Capture,
    PixelCloud,
    Roi,
    cloud_from_capture,
    fill_surface_gaps,
    locate_large,
    smooth_depth,
)
from backend.robot import UR10E, RobotDescription, ToolCalibration, load_tool_calibration

from .approach import Approach, plan_start_approach
from .cell import CellDescription
from .collision import CollisionChecker
from .cspace import preplan
from .environment import environment_checker
from .errors import NoPlanError, PlanInputError
from .estimates import (
    ExecutionModel,
    contact_path_breaks,
    estimate_duration,
    plan_segments,
    region_coverage,
)
from .motion import SPEED_SCALE
from .plan_result import Plan
from .raster import raster_path
from .raster_lines import Direction

Progress = Callable[[float, str], None]
"""Called with (fraction done, stage name)."""


@functools.lru_cache(maxsize=8)
def _tool(name: str) -> ToolCalibration:
    """A tool calibration by name, parsed once (calibrations are immutable)."""
    return load_tool_calibration(name)


def plan_checker(
    cloud: PixelCloud,
    capture: Capture,
    *,
    tool: ToolCalibration,
    robot: RobotDescription,
    margin_m: float,
    carve: bool,
    cell: CellDescription | None,
) -> CollisionChecker:
    """The collision checker of a capture under the unseen-space policy
    (:func:`~backend.planning.environment.environment_checker`): known free is the arm's
    own way to the capture configuration."""
    path = capture.joint_path_to_capture
    if path is None and capture.joint_positions is not None:
        path = np.asarray(capture.joint_positions, dtype=np.float64)[None]
    return environment_checker(
        cloud,
        known_free_path=path,
        cell=cell,
        tool=tool,
        robot=robot,
        margin_m=margin_m,
        carve=carve,
    )


JOINT_RANGE_MARGIN_RAD = 0.17
"""How far inside its range [rad] every joint of a planned scan configuration stays: the
executor's protective stop fires 0.02 rad before a limit
(``backend.control.SafetyLimits.joint_margin_rad``), and in contact the arm departs from
the planned configurations as it turns onto the measured normal (up to ~0.14 rad on the
wrists on the hull; the executor tolerates 0.15 rad before a transfer). A wrist planned
at its ±2π limit otherwise stops the scan; the margin costs nothing there (the other wrap
is in range)."""


def inside_ranges(
    robot: RobotDescription, margin_rad: float = JOINT_RANGE_MARGIN_RAD
) -> RobotDescription:
    """``robot`` with every joint range shrunk by ``margin_rad`` at both ends (what the
    scan configurations are planned in)."""
    return dataclasses.replace(
        robot, q_min=robot.q_min + margin_rad, q_max=robot.q_max - margin_rad
    )


def make_plan(
    capture: Capture,
    roi: Roi,
    *,
    strategy: Literal["closest", "longest", "shortest"] = "longest",
    direction: Direction = "rows",
    spacing_m: float = 0.020,
    step_m: float = 0.010,
    tool: ToolCalibration | str = "cw_probe",
    margin_m: float = 0.01,
    jump_threshold_rad: float = 0.5,
    locate: Literal["large", "none"] = "large",
    standoff_m: float = 0.02,
    lift_gap_m: float = 0.03,
    rrt_time_s: float = 2.0,
    seed: int = 0,
    robot: RobotDescription = UR10E,
    progress: Progress | None = None,
    carve: bool = True,
    execution: ExecutionModel | None = None,
    cell: CellDescription | None = None,
) -> Plan:
    """Plan a raster scan of the operator's region of a capture.

    Args:
        capture: The RGB-D capture (cloud, camera pose, robot configuration).
        roi: Operator polygons on the colour image (even-odd rule).
        strategy: First start configuration (Alg. 3): ``closest`` to the capture
            configuration, ``longest`` collision-free chain, ``shortest`` joint travel.
        direction: Raster lines along pixel ``rows`` or ``cols``.
        spacing_m: Largest distance between adjacent lines on the surface [m]
            (probe aperture 25 mm minus the overlap).
        step_m: Largest step between waypoints along a line [m].
        tool: Tool calibration or name.
        margin_m: Collision safety margin [m].
        jump_threshold_rad: Alg. 3's L, the largest joint step in contact [rad].
        locate: ``large``: keep only the DBSCAN cluster closest to the camera inside the
            region; ``none``: the region as drawn.
        standoff_m: Height above the surface where the approach ends and to which
            transfers lift [m].
        lift_gap_m: Segment starts farther than this from the last waypoint are reached
            by a transfer; nearer ones in contact [m].
        rrt_time_s: RRT-Connect time budget of the approach [s].
        seed: Seed of the planner's randomness.
        robot: Arm description.
        progress: Called with (fraction done, stage name).
        carve: Apply the unseen-space policy of ``cell`` (docs/collision.md): the space
            behind the observed depth and its continuation past the image's edge is
            occupied, the arm's way to the capture and declared zones free; ``False``:
            only the cloud is the environment.
        execution: What the duration estimate assumes of the executor.
        cell: The station's cell description (fixtures, free zones, floor); None: the
            default policy.

    Raises:
        PlanInputError: for invalid options or a region without surface data.
        NoPlanError: when no waypoint can be reached collision-free.
    """
    say = progress or (lambda f, s: None)
    timings: dict[str, float] = {}
    t_all = time.perf_counter()

    def lap(name: str, t0: float) -> float:
        t1 = time.perf_counter()
        timings[name] = round(1e3 * (t1 - t0), 3)
        return t1

    cal = tool if isinstance(tool, ToolCalibration) else _tool(tool)
    if locate not in ("large", "none"):
        raise PlanInputError(f"locate must be 'large' or 'none', got {locate!r}", field="locate")
    if not standoff_m > 0:
        raise PlanInputError(f"standoff_m must be > 0 m, got {standoff_m}", field="standoff_m")
    t = time.perf_counter()
    say(0.0, "cloud")
    W, H = capture.intrinsics.width, capture.intrinsics.height
    region = roi.mask(W, H)
    if not region.any():
        raise PlanInputError("the region of interest selects no pixel of the image", field="roi")
    gaps = fill_surface_gaps(smooth_depth(capture.depth_m), capture.rgb, region)
    capture = dataclasses.replace(capture, depth_m=gaps.depth_m)
    cloud = cloud_from_capture(capture)
    t = lap("cloud", t)
    if not cloud.in_mask(region).any():
        raise PlanInputError(
            "the region of interest has no depth data (nothing the camera measured)", field="roi"
        )
    if locate == "large":
        say(0.1, "locate")
        part = locate_large(cloud, region=region)
        region = region & part.image_mask
        if not region.any():
            raise PlanInputError(
                "the region of interest does not overlap the located part", field="roi"
            )
    t = lap("locate_roi", t)
    say(0.2, "raster")
    raster = raster_path(cloud, region, direction=direction, spacing_m=spacing_m, step_m=step_m)
    t = lap("raster", t)
    say(0.35, "collision model")
    checker = plan_checker(
        cloud, capture, tool=cal, robot=robot, margin_m=margin_m, carve=carve, cell=cell
    )
    t = lap("collision_model", t)
    say(0.5, "configuration space")
    q_now = capture.joint_positions
    approaches: dict[bytes, Approach | str] = {}

    def approach_to(q_start: F64, T_first: F64) -> Approach | str:
        """The approach to a first configuration (cached), or why there is none."""
        key = np.round(q_start, 9).tobytes()
        if key not in approaches:
            assert q_now is not None
            try:
                approaches[key] = plan_start_approach(
                    checker,
                    q_now,
                    T_first,
                    q_start,
                    standoff_m=standoff_m,
                    rrt_time_s=rrt_time_s,
                    seed=seed,
                    robot=robot,
                )
            except NoPlanError as exc:
                approaches[key] = exc.message
        return approaches[key]

    def accept(q_start: F64, T_first: F64) -> bool:
        return not isinstance(approach_to(q_start, T_first), str)

    cs = preplan(
        raster.T_base_tcp,
        checker,
        strategy=strategy,
        q_current=q_now,
        jump_threshold=jump_threshold_rad,
        segment=raster.segment,
        lift_gap_m=lift_gap_m,
        standoff_m=standoff_m,
        seed=seed,
        accept_start=None if q_now is None else accept,
        robot=inside_ranges(robot),
    )
    t = lap("cspace", t)
    say(0.85, "approach")
    approach: Approach | None = None
    approach_error: str | None = None if q_now is not None else "the capture has no joint positions"
    if q_now is not None:
        got = approach_to(cs.joint_path[0], cs.tool_poses[0])
        if isinstance(got, str):
            approach_error = got
        else:
            approach = got
    t = lap("approach", t)
    timings["total"] = round(1e3 * (time.perf_counter() - t_all), 3)
    say(1.0, "done")
    model = execution or ExecutionModel()
    points = cs.tool_poses[:, :3, 3]
    breaks = contact_path_breaks(points.shape[0], cs.transfers)
    aperture = 0.5 * float(min(cal.probe_face_size))
    reasons: dict[str, int] = {}
    for rej in cs.rejected:
        reasons[rej.reason] = reasons.get(rej.reason, 0) + 1
    options = {
        "strategy": strategy,
        "direction": direction,
        "spacing_m": spacing_m,
        "step_m": step_m,
        "tool": cal.name,
        "margin_m": margin_m,
        "jump_threshold_rad": jump_threshold_rad,
        "locate": locate,
        "standoff_m": standoff_m,
        "lift_gap_m": lift_gap_m,
        "seed": seed,
        "carve": carve,
        "speed_scale": SPEED_SCALE,
    }
    meta = {
        "scene": capture.meta.get("scene"),
        "station": capture.meta.get("station"),
        "capture_joint_positions": None if q_now is None else np.asarray(q_now).tolist(),
        "n_raster_waypoints": len(raster),
        "n_waypoints": int(cs.waypoint_index.size),
        "n_rejected": len(cs.rejected),
        "rejection_breakdown": reasons,
        "n_lines": int(raster.line_keys.size),
        "n_chains": len(cs.chains),
        "n_transfers": len(cs.transfers),
        "n_reconfigurations": sum(t.kind == "reconfiguration" for t in cs.transfers),
        "planned_fraction": round(region_coverage(cloud, region, points, breaks, aperture), 4),
        "depth_filled_px": int(gaps.filled.sum()),
        "collision_stats": dict(checker.stats),
        "cspace_stats": {k: round(float(v), 3) for k, v in cs.stats.items()},
        "approach_error": approach_error,
        "execution_model": {
            "speed_m_s": model.speed_m_s,
            "couple_speed_m_s": model.couple_speed_m_s,
            "lift_speed_m_s": model.lift_speed_m_s,
            "settle_s": model.settle_s,
        },
        "estimated_duration_s": estimate_duration(approach, points, breaks, cs.transfers, model),
    }
    return Plan(
        raster,
        cs,
        approach,
        plan_segments(raster.segment, cs.waypoint_index, cs.transfers),
        options,
        timings,
        meta,
    )
