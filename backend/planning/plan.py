"""The whole planning pipeline and the ``plan.json`` document (docs/plan-format.md).

capture → cloud → (locate) → region of interest → raster waypoints → collision model →
configuration-space pre-planning (Alg. 3) → approach (line or RRT-Connect) → plan.
"""

from __future__ import annotations

import functools
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from backend.core.transforms import invert_T, make_T
from backend.perception.capture import Capture
from backend.perception.cloud import cloud_from_capture
from backend.perception.locate import locate_large
from backend.perception.roi import Roi
from backend.robot import (
    UR10E,
    RobotDescription,
    ToolCalibration,
    ik_flange,
    load_tool_calibration,
    nearest_solution,
)

from .approach import Approach, path_free, plan_approach, time_parameterize
from .collision import CollisionChecker
from .cspace import CSpacePlan, Rejection, preplan
from .errors import NoPlanError, PlanInputError
from .freespace import FreeSpace
from .raster import Direction, RasterPath, raster_path

F64 = NDArray[np.float64]
PLAN_FORMAT_VERSION = 1
Progress = Callable[[float, str], None]


@dataclass(frozen=True)
class Plan:
    """A collision-checked scan plan.

    Attributes:
        raster: Every raster waypoint (before rejection), in snake order.
        cspace: Alg. 3 result (which waypoints are kept, their configurations).
        approach: Path from the capture configuration to the start (None when the
            capture carries no joint positions).
        segment: (K,) segment id of each kept waypoint (a rejected waypoint splits).
        options: The options the plan was made with.
        timings_ms: Wall time per stage [ms].
        meta: Capture metadata (scene, station) and counts.
    """

    raster: RasterPath
    cspace: CSpacePlan
    approach: Approach | None
    segment: NDArray[np.int64]
    options: dict[str, Any]
    timings_ms: dict[str, float]
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def waypoint_index(self) -> NDArray[np.int64]:
        return self.cspace.waypoint_index

    @property
    def tool_poses(self) -> F64:
        """(K, 4, 4) T_base_tcp of the kept waypoints."""
        return self.raster.T_base_tcp[self.cspace.waypoint_index]

    @property
    def joint_path(self) -> F64:
        return self.cspace.joint_path

    def to_dict(self) -> dict[str, Any]:
        """The ``plan.json`` document (see docs/plan-format.md)."""
        r, c = self.raster, self.cspace
        idx = c.waypoint_index
        wps = [
            {
                "index": int(i),
                "p": r.points[i].tolist(),
                "n": r.normals[i].tolist(),
                "segment": int(s),
                "line": int(r.line[i]),
                "interpolated": bool(r.interpolated[i]),
                "pixel": r.pixels[i].tolist(),
            }
            for i, s in zip(idx, self.segment, strict=True)
        ]
        ap = None
        if self.approach is not None:
            ap = {
                "path": self.approach.path.tolist(),
                "times": self.approach.times.tolist(),
                "used_rrt": self.approach.used_rrt,
                "duration_s": self.approach.duration_s,
                "length_rad": self.approach.length_rad,
                "checked_resolution_rad": self.approach.checked_resolution_rad,
            }
        return {
            "format": "hullscan.plan",
            "version": PLAN_FORMAT_VERSION,
            "frame": "base",
            "units": {"length": "m", "angle": "rad", "time": "s"},
            "options": self.options,
            "meta": self.meta,
            "waypoints": wps,
            "tool_poses": self.tool_poses.tolist(),
            "joint_path": c.joint_path.tolist(),
            "approach": ap,
            "strategy": c.strategy,
            "chosen_candidate": c.chosen,
            "candidates": [
                {"q": k.q.tolist(), "branch": k.branch, "gen_count": k.gen_count, "cost": k.cost}
                for k in c.candidates
            ],
            "rejected": [_rejection(r, rej) for rej in c.rejected],
            "timings_ms": self.timings_ms,
        }

    def write(self, path: str | Path) -> Path:
        """Write ``plan.json``; returns the path."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(self.to_dict(), indent=1))
        return p


def _rejection(r: RasterPath, rej: Rejection) -> dict[str, Any]:
    return {
        "index": rej.index,
        "p": r.points[rej.index].tolist(),
        "segment": int(r.segment[rej.index]),
        "reason": rej.reason,
        "detail": rej.detail,
    }


@functools.lru_cache(maxsize=8)
def _tool(name: str) -> ToolCalibration:
    """A tool calibration by name, parsed once (calibrations are immutable)."""
    return load_tool_calibration(name)


def _segments(raster_segment: NDArray[np.int64], idx: NDArray[np.int64]) -> NDArray[np.int64]:
    """Renumber segments of kept waypoints; a gap left by a rejected waypoint splits one."""
    if idx.size == 0:
        return np.zeros(0, dtype=np.int64)
    new = np.r_[True, (np.diff(idx) != 1) | (np.diff(raster_segment[idx]) != 0)]
    return np.cumsum(new).astype(np.int64) - 1


def pre_contact(
    checker: CollisionChecker,
    T_base_tcp: F64,
    q_start: F64,
    standoff_m: float,
    robot: RobotDescription,
) -> F64 | None:
    """Configuration (6,) with the tcp ``standoff_m`` back along the tool axis from the
    first waypoint, nearest to the start; None if it (or the final leg) collides."""
    T_pre = T_base_tcp @ make_T(np.eye(3), [0.0, 0.0, -standoff_m])
    ik = ik_flange(T_pre @ invert_T(checker.tool.T_flange_tcp), robot=robot)
    q = nearest_solution(ik.q[0], q_start, robot=robot)
    if not np.all(np.isfinite(q)):
        return None
    leg_ok = path_free(checker, np.stack([q, q_start]), 0.005, patch_centers=None)
    if leg_ok:
        return np.asarray(q)
    # The last leg ends in contact: leave the contact patch out of the tool check.
    from .approach import interpolate

    states = interpolate(q, q_start, 0.005)
    patch = np.broadcast_to(T_base_tcp[:3, 3], (states.shape[0], 3))
    return np.asarray(q) if bool(np.all(checker.free(states, patch_centers=patch))) else None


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
    standoff_m: float = 0.05,
    rrt_time_s: float = 5.0,
    seed: int = 0,
    robot: RobotDescription = UR10E,
    progress: Progress | None = None,
    carve: bool = True,
) -> Plan:
    """Plan a raster scan of the operator's region of a capture.

    Args:
        capture: The RGB-D capture (cloud, camera pose, robot configuration).
        roi: Operator polygons on the colour image (even-odd rule).
        strategy: Start configuration choice (Alg. 3): ``closest`` to the capture
            configuration, ``longest`` collision-free chain, ``shortest`` joint travel.
        direction: Raster lines along pixel ``rows`` or ``cols``.
        spacing_m: Largest distance between adjacent lines on the surface [m]
            (probe aperture 25 mm minus the overlap).
        step_m: Largest step between waypoints along a line [m].
        tool: Tool calibration or name.
        margin_m: Collision safety margin [m].
        jump_threshold_rad: Alg. 3's L, the largest joint step between waypoints [rad].
        locate: ``large``: keep only the DBSCAN cluster closest to the camera inside the
            region; ``none``: the region as drawn.
        standoff_m: The approach ends this far back along the tool axis from the first
            waypoint, then descends to it [m].
        rrt_time_s: RRT-Connect time budget [s].
        seed: Seed of the planner's randomness.
        robot: Arm description.
        progress: Called with (fraction done, stage name).
        carve: Treat the space behind the observed depth (and past the image's edge)
            as occupied (:class:`~backend.planning.freespace.FreeSpace`); ``False``:
            only the cloud is the environment.

    Raises:
        PlanInputError: for invalid options or an empty region.
        NoPlanError: when no waypoint can be reached collision-free or no approach exists.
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
    t = time.perf_counter()
    say(0.0, "cloud")
    cloud = cloud_from_capture(capture)
    t = lap("cloud", t)
    W, H = capture.intrinsics.width, capture.intrinsics.height
    region = roi.mask(W, H)
    if locate == "large":
        say(0.1, "locate")
        part = locate_large(cloud)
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
    checker = CollisionChecker(
        cloud.points,
        tool=cal,
        robot=robot,
        margin_m=margin_m,
        free_space=FreeSpace.from_cloud(cloud) if carve else None,
    )
    t = lap("collision_model", t)
    say(0.5, "configuration space")
    q_now = capture.joint_positions
    cs = preplan(
        raster.T_base_tcp,
        checker,
        strategy=strategy,
        q_current=q_now,
        jump_threshold=jump_threshold_rad,
        segment=raster.segment,
        robot=robot,
    )
    t = lap("cspace", t)
    say(0.75, "approach")
    approach = None
    approach_error: str | None = None if q_now is not None else "the capture has no joint positions"
    if q_now is not None:
        q_start = cs.joint_path[0]
        T0 = raster.T_base_tcp[cs.waypoint_index[0]]
        q_pre = pre_contact(checker, T0, q_start, standoff_m, robot) if standoff_m > 0 else None
        target = q_start if q_pre is None else q_pre
        try:
            ap = plan_approach(
                checker, q_now, target, rrt_time_s=rrt_time_s, seed=seed, robot=robot
            )
        except NoPlanError as exc:
            # The scan itself is still valid; the executor must not start without an
            # approach, so the reason goes into the plan instead of losing the plan.
            approach_error = exc.message
        else:
            path = ap.path if q_pre is None else np.vstack([ap.path, q_start])
            approach = Approach(
                path, time_parameterize(path, robot), ap.used_rrt, ap.checked_resolution_rad
            )
    t = lap("approach", t)
    timings["total"] = round(1e3 * (time.perf_counter() - t_all), 3)
    say(1.0, "done")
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
        "seed": seed,
        "carve": carve,
    }
    meta = {
        "scene": capture.meta.get("scene"),
        "station": capture.meta.get("station"),
        "n_raster_waypoints": len(raster),
        "n_waypoints": int(cs.waypoint_index.size),
        "n_rejected": len(cs.rejected),
        "n_lines": int(raster.line_keys.size),
        "collision_stats": dict(checker.stats),
        "approach_error": approach_error,
    }
    if cs.waypoint_index.size == 0:
        raise NoPlanError("no waypoint survived the pre-planning")
    return Plan(
        raster, cs, approach, _segments(raster.segment, cs.waypoint_index), options, timings, meta
    )
