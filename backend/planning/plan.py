"""The whole planning pipeline and the ``plan.json`` document (docs/plan-format.md).

capture → cloud → (locate) → region of interest → raster waypoints → collision model →
configuration-space pre-planning (Alg. 3 chains joined by transfers) → approach (line or
RRT-Connect) → plan, with the planned share of the region and the scan's estimated
duration.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from backend.perception.capture import Capture
from backend.perception.cloud import PixelCloud, cloud_from_capture
from backend.perception.depth_filter import fill_surface_gaps, smooth_depth
from backend.perception.locate import locate_large
from backend.perception.roi import Roi
from backend.robot import UR10E, RobotDescription, ToolCalibration, load_tool_calibration

from .approach import Approach, plan_start_approach
from .cell import CellDescription
from .collision import CollisionChecker
from .cspace import CSpacePlan, Rejection, preplan
from .environment import environment_checker
from .errors import NoPlanError, PlanInputError
from .motion import SPEED_SCALE
from .raster import Direction, RasterPath, raster_path
from .transfers import Transfer

F64 = NDArray[np.float64]
PLAN_FORMAT_VERSION = 2
Progress = Callable[[float, str], None]


@dataclass(frozen=True)
class ExecutionModel:
    """What the duration estimate assumes of the executor (``backend.control.ScanConfig``'s
    defaults), SI.

    Attributes:
        speed_m_s: Tcp speed along the sweeps [m/s].
        couple_speed_m_s: Force-guarded descent speed [m/s].
        lift_speed_m_s: Mean speed of a lift along the tool axis [m/s].
        settle_s: Force settling after each coupling [s].
    """

    speed_m_s: float = 0.03
    couple_speed_m_s: float = 0.01
    lift_speed_m_s: float = 0.02
    settle_s: float = 0.3


@dataclass(frozen=True)
class Plan:
    """A collision-checked scan plan.

    Attributes:
        raster: Every raster waypoint (before rejection), in snake order.
        cspace: Alg. 3 result (kept waypoints, their configurations, chains, transfers).
        approach: Path from the capture configuration to the standoff above the first
            waypoint (None when none was found; ``meta["approach_error"]`` says why).
        segment: (K,) segment id of each kept waypoint (a rejected waypoint splits).
        options: The options the plan was made with.
        timings_ms: Wall time per stage [ms].
        meta: Capture metadata (scene, station), counts, coverage, duration estimate.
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
        return self.cspace.tool_poses

    @property
    def joint_path(self) -> F64:
        return self.cspace.joint_path

    @property
    def transfers(self) -> tuple[Transfer, ...]:
        return self.cspace.transfers

    def to_dict(self) -> dict[str, Any]:
        """The ``plan.json`` document (see docs/plan-format.md)."""
        r, c = self.raster, self.cspace
        idx = c.waypoint_index
        chain_of = np.zeros(idx.size, dtype=np.int64)
        for k, ch in enumerate(c.chains):
            chain_of[ch.first : ch.first + ch.count] = k
        wps = [
            {
                "index": int(i),
                "p": r.points[i].tolist(),
                "n": r.normals[i].tolist(),
                "segment": int(s),
                "line": int(r.line[i]),
                "interpolated": bool(r.interpolated[i]),
                "pixel": r.pixels[i].tolist(),
                "chain": int(ch),
            }
            for i, s, ch in zip(idx, self.segment, chain_of, strict=True)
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
                "standoff_m": self.approach.standoff_m,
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
            "chains": [
                {
                    "first": ch.first,
                    "count": ch.count,
                    "branch": ch.branch,
                    "gen_count": ch.gen_count,
                    "cost": ch.cost,
                }
                for ch in c.chains
            ],
            "transfers": [_transfer(t) for t in c.transfers],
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


def _transfer(t: Transfer) -> dict[str, Any]:
    return {
        "before": t.before,
        "kind": t.kind,
        "standoff_m": t.standoff_m,
        "path": t.path.tolist(),
        "times": t.times.tolist(),
        "used_rrt": t.used_rrt,
        "duration_s": t.duration_s,
    }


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


def _segments(
    raster_segment: NDArray[np.int64], idx: NDArray[np.int64], transfers: tuple[Transfer, ...]
) -> NDArray[np.int64]:
    """Renumber segments of kept waypoints; a gap left by a rejected waypoint and a
    transfer split one."""
    if idx.size == 0:
        return np.zeros(0, dtype=np.int64)
    new = np.r_[True, (np.diff(idx) != 1) | (np.diff(raster_segment[idx]) != 0)]
    for t in transfers:
        new[t.before] = True
    return np.cumsum(new).astype(np.int64) - 1


def contact_path_breaks(n: int, transfers: tuple[Transfer, ...]) -> NDArray[np.bool_]:
    """(n,) True where the step into kept waypoint k is not made in contact (k = 0 and
    every transfer's ``before``)."""
    brk = np.zeros(n, dtype=bool)
    if n:
        brk[0] = True
    for t in transfers:
        brk[t.before] = True
    return brk


def region_coverage(
    cloud: PixelCloud,
    region: NDArray[np.bool_],
    points: F64,
    breaks: NDArray[np.bool_],
    radius_m: float,
    *,
    stride_px: int = 4,
) -> float:
    """Share of the region's captured surface within ``radius_m`` of the contact path.

    Args:
        cloud: The capture's cloud.
        region: (H, W) selected pixels.
        points: (K, 3) kept waypoints in order.
        breaks: (K,) True where the path is not continued in contact into waypoint k.
        radius_m: Half the probe aperture [m].
        stride_px: Pixel subsampling of the region.
    """
    sub = np.zeros_like(region)
    sub[::stride_px, ::stride_px] = region[::stride_px, ::stride_px]
    pts = cloud.points[cloud.in_mask(sub)]
    if pts.shape[0] == 0:
        return 0.0
    if points.shape[0] == 0:
        return 0.0
    # the polyline sampled at ≤ 2 mm: the distance to it is exact to 1 mm
    samples = [points[:1]]
    for k in range(1, points.shape[0]):
        if breaks[k]:
            samples.append(points[k : k + 1])
            continue
        d = float(np.linalg.norm(points[k] - points[k - 1]))
        m = max(int(np.ceil(d / 0.002)), 1)
        t = np.linspace(0.0, 1.0, m + 1)[1:, None]
        samples.append(points[k - 1] + t * (points[k] - points[k - 1]))
    S = np.concatenate(samples)
    d, _ = cKDTree(S).query(pts, k=1, distance_upper_bound=radius_m + 0.002)
    return float(np.mean(d <= radius_m + 0.001))


def estimate_duration(
    approach: Approach | None,
    points: F64,
    breaks: NDArray[np.bool_],
    transfers: tuple[Transfer, ...],
    model: ExecutionModel,
) -> dict[str, float]:
    """The scan's estimated duration [s] by part: approach, sweeps, transfers (lift,
    joint move, descent and settling), total."""
    step = np.r_[0.0, np.linalg.norm(np.diff(points, axis=0), axis=1)]
    sweep = float(step[~breaks].sum()) / model.speed_m_s
    first_standoff = approach.standoff_m if approach is not None else 0.0
    couple0 = first_standoff / model.couple_speed_m_s + model.settle_s
    moves = sum(t.duration_s for t in transfers)
    ups = sum(t.standoff_m / model.lift_speed_m_s for t in transfers)
    downs = sum(t.standoff_m / model.couple_speed_m_s + model.settle_s for t in transfers)
    ap = approach.duration_s if approach is not None else 0.0
    out = {
        "approach_s": ap + couple0,
        "sweeps_s": sweep,
        "transfers_s": moves + ups + downs,
    }
    out["total_s"] = sum(out.values())
    return {k: round(v, 3) for k, v in out.items()}


def _checker(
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
    checker = _checker(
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
        robot=robot,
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
        _segments(raster.segment, cs.waypoint_index, cs.transfers),
        options,
        timings,
        meta,
    )
