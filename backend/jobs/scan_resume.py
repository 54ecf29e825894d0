"""Durable progress of a ``scan`` job and how a resumed attempt continues it.

While it runs, a scan keeps its **checkpoint** in its job row (``result = {"checkpoint":
{...}}``, each write fenced on the attempt, like every write of a worker):

- ``segments_done`` / ``next_waypoint``: how many segments (contact runs, see
  :mod:`backend.control.checkpoint`) are complete and where the next one starts;
- ``parts``: digests of registered ``application/x-npz`` artifacts, one per completed
  segment, holding its telemetry rows and A-scans. A part is stored and registered before
  the row names it, in one transaction with that row update, so a crash leaves either the
  previous checkpoint or the new one (at worst an unnamed file ``hullscan artifacts gc``
  removes);
- ``robot``: the last configuration the scan recorded durably (``q`` [rad], ``t_s`` on the
  scan's clock [s], ``force_n`` the pressing force [N]), written at every checkpoint and at most every
  :data:`ROBOT_PERSIST_S` of wall time in between;
- ``resumes``: one entry per resumed attempt (segment, waypoint, lift, planned motion).

The row's ``result`` is replaced by the scan's result when it succeeds; a failed, aborted
or cancelled scan keeps its checkpoint there, so the data of its completed segments stays
stored and named.

A resumed attempt (the operator's ``resume`` of an ``interrupted`` scan) rebuilds the
planner's collision model of the plan's capture (:func:`resume_checker`), retracts, takes a
checked joint path (:func:`backend.planning.plan_approach`) to the standoff configuration the
plan already checked above the first incomplete segment, and continues from there.
"""

from __future__ import annotations

import dataclasses
import time
from typing import TYPE_CHECKING, Any

import numpy as np
from sqlalchemy.orm import Session, sessionmaker

from backend.core.arrays import F64
from backend.storage import ArtifactStore

from .context import JobContext
from .errors import JobError

if TYPE_CHECKING:
    from backend.control import ResumeFrom, ScanPlan, SegmentCheckpoint
    from backend.planning import CollisionChecker

ROBOT_PERSIST_S = 0.5
"""Shortest wall time between two writes of the robot's configuration to the job row [s]."""


class ScanResumeError(JobError):
    """A scan cannot be resumed from its checkpoint (the message says why and what to do)."""


class ScanProgress:
    """The checkpoint of one scan job, kept in step with its row.

    Args:
        ctx: The job's context.
        plan_id: The plan the scan executes (a checkpoint of another plan is refused).
    """

    def __init__(self, ctx: JobContext, *, plan_id: str) -> None:
        self.ctx = ctx
        self.plan_id = plan_id
        self.data: dict[str, Any] = ctx.read_checkpoint() or {}
        if self.data and self.data.get("plan_id") != plan_id:
            raise ScanResumeError(
                f"the job's checkpoint is of plan {self.data.get('plan_id')!r}, not {plan_id!r}"
            )
        self.data.setdefault("plan_id", plan_id)
        self.data.setdefault("segments_done", 0)
        self.data.setdefault("next_waypoint", 0)
        self.data.setdefault("parts", [])
        self.data.setdefault("resumes", [])
        self._t_offset_s = 0.0
        self._last_write = 0.0
        self.planned_motion: dict[str, Any] = {}
        """What the resume motion planner did (filled when it ran)."""

    @property
    def resuming(self) -> bool:
        """Whether an earlier attempt of this job moved the robot (this one resumes it)."""
        return "robot" in self.data

    @property
    def robot_q(self) -> F64 | None:
        """(6,) the last configuration recorded durably [rad], or None."""
        robot = self.data.get("robot")
        return None if robot is None else np.asarray(robot["q"], dtype=np.float64)

    def recorder_parts(self, store: ArtifactStore) -> list[bytes]:
        """The stored parts' bytes, in order."""
        try:
            return [store.read_bytes(d) for d in self.data["parts"]]
        except Exception:
            raise ScanResumeError(
                "a checkpoint part of this scan is missing from the store; abort the job"
            ) from None

    def start_attempt(self, *, t_offset_s: float) -> None:
        """This attempt's cell clock starts at zero; its times follow ``t_offset_s`` [s]."""
        self._t_offset_s = t_offset_s

    @property
    def robot_force_n(self) -> float:
        """The pressing force [N] recorded with :attr:`robot_q` (0 without one)."""
        return float((self.data.get("robot") or {}).get("force_n", 0.0))

    def on_state(self, q: F64, t_s: float, force_n: float) -> None:
        """Persist the robot's configuration and pressing force [N] (rate-limited; ``t_s``
        on the cell's clock)."""
        now = time.monotonic()
        if now - self._last_write < ROBOT_PERSIST_S:
            return
        self._last_write = now
        self._set_robot(q, t_s + self._t_offset_s, force_n)
        self._write()

    def on_segment(self, cp: SegmentCheckpoint) -> None:
        """Store a completed segment's recording and advance the checkpoint (durably)."""
        from backend.control import checkpoint_bytes
        from backend.db import crud

        info = self.ctx.store.put_bytes(checkpoint_bytes(cp))
        self.data["parts"] = [*self.data["parts"], info.digest]
        self.data["segments_done"] = cp.segment + 1
        self.data["next_waypoint"] = cp.next_waypoint
        self._set_robot(cp.q, cp.t_s, cp.force_n)
        with self.ctx.session_factory() as session:
            crud.register_artifact(
                session,
                info=info,
                media_type="application/x-npz",
                original_name=f"scan-checkpoint-{self.ctx.job_id}-{cp.segment}.npz",
            )
            self.ctx.save_checkpoint(self.data, session=session)
        self._last_write = time.monotonic()

    def note_resume(self, entry: dict[str, Any]) -> None:
        """Record how this attempt resumed (durably)."""
        self.data["resumes"] = [*self.data["resumes"], entry]
        self._write()

    def _set_robot(self, q: F64, t_s: float, force_n: float) -> None:
        self.data["robot"] = {
            "q": [float(v) for v in q],
            "t_s": float(t_s),
            "force_n": float(force_n),
            "attempt": self.ctx.attempt,
        }

    def _write(self) -> None:
        with self.ctx.session_factory() as session:
            self.ctx.save_checkpoint(self.data, session=session)


def resume_checker(
    factory: sessionmaker[Session], store: ArtifactStore, *, plan_id: str
) -> CollisionChecker:
    """The planner's collision checker for ``plan_id``, rebuilt from its capture as the
    ``plan`` job built it (the same depth filtering of the region, unseen-space policy,
    tool, margin and cell).

    Raises:
        ScanResumeError: The plan row does not say how it was planned (not made by the
            ``plan`` job), or its capture is gone.
    """
    from backend.db import crud
    from backend.perception import cloud_from_capture, fill_surface_gaps, parse_roi, smooth_depth
    from backend.planning import parse_cell, plan_checker
    from backend.robot import UR10E, load_tool_calibration

    from .capture_io import load_capture
    from .references import read_plan_document

    # Read, then close the session before the seconds of computing: on SQLite an open
    # transaction holds the write lock, which the heartbeat thread needs.
    with factory() as session:
        row = crud.get_plan(session, plan_id=plan_id)
        params, capture_id = dict(row.params or {}), row.capture_id
        if "roi" not in params or capture_id is None:
            raise ScanResumeError(
                f"plan {plan_id} was not made by the plan job, so its collision model cannot "
                "be rebuilt for a checked motion to the next segment; abort the job (its data "
                "is kept)"
            )
        doc, _ = read_plan_document(session, store, plan_id=plan_id)
        capture = load_capture(session, store, capture_id=capture_id)
    opts = doc.get("options", {})
    W, H = capture.intrinsics.width, capture.intrinsics.height
    region = parse_roi(params["roi"]).mask(W, H)
    gaps = fill_surface_gaps(smooth_depth(capture.depth_m), capture.rgb, region)
    capture = dataclasses.replace(capture, depth_m=gaps.depth_m)
    cell = params.get("cell")
    return plan_checker(
        cloud_from_capture(capture),
        capture,
        tool=load_tool_calibration(str(opts.get("tool", "cw_probe"))),
        robot=UR10E,
        margin_m=float(opts.get("margin_m", 0.01)),
        carve=bool(opts.get("carve", True)),
        cell=None if cell is None else parse_cell(cell),
    )


def plan_resume(
    ctx: JobContext, progress: ScanProgress, plan: ScanPlan, *, lift_gap_m: float, seed: int
) -> ResumeFrom:
    """Where and how a resumed attempt continues (see the module docstring).

    Raises:
        ScanResumeError: No checked standoff configuration for the segment (a version-1
            plan), no collision model, or no collision-free motion to it.
    """
    from backend.control import (
        ResumeFrom,
        recorder_from_parts,
        segment_starts,
        standoff_configuration,
    )
    from backend.planning import NoPlanError, plan_approach

    b = int(progress.data["next_waypoint"])
    k = int(progress.data["segments_done"])
    starts = segment_starts(plan, lift_gap_m=lift_gap_m)
    if b < len(plan) and (k >= len(starts) or starts[k] != b):
        raise ScanResumeError(
            f"the checkpoint's segment {k} (waypoint {b}) is not a segment of plan "
            f"{progress.plan_id}"
        )
    robot = progress.data["robot"]
    rec = recorder_from_parts(progress.recorder_parts(ctx.store), t_offset_s=robot["t_s"])
    target = standoff_configuration(plan, b) if b < len(plan) else None
    if b < len(plan) and target is None:
        raise ScanResumeError(
            f"plan {progress.plan_id} has no checked standoff configuration above waypoint "
            f"{b} (a version-1 plan), so the scan cannot continue there; abort the job"
        )
    checker: CollisionChecker | None = None
    if target is not None:
        checker = resume_checker(ctx.session_factory, ctx.store, plan_id=progress.plan_id)
    planned = progress.planned_motion

    def motion(q_from: F64) -> tuple[F64, F64]:
        assert checker is not None and target is not None
        try:
            ap = plan_approach(checker, q_from, target, seed=seed, speed_scale=plan.speed_scale)
        except NoPlanError as exc:
            raise ScanResumeError(
                f"no collision-free motion from where the robot stands to segment {k} "
                f"(waypoint {b}): {exc.message}; the robot is retracted, abort the job"
            ) from None
        planned.update(used_rrt=ap.used_rrt, duration_s=ap.duration_s, q_from=q_from.tolist())
        return ap.path, ap.times

    return ResumeFrom(segment=k, first_waypoint=b, recorder=rec, motion=motion)
