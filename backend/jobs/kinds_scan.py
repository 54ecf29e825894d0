"""The ``scan`` job kind: execute a plan in the job's cell (``ctx.cell``) and persist everything.

Params: scene (a built-in name), station, plan_id (a stored plan: its plan.json is read from
the artifact store), speed. The local CLI (``hullscan scan --plan FILE``) is what runs a plan
file, in the operator's own process. Progress is
``waypoint i of N`` with the stage; live robot state is published as ``robot.state``
events at about 25 Hz of wall time. Results: a scan row (state ``completed``, or
``aborted`` after a protective stop, with its reason), C-scan rows (amplitude, tof,
friction), a twin row and the artifacts. A protective stop ends the job failed with the
reason, after the data recorded so far has been stored.
"""

from __future__ import annotations

import tempfile
import time
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from .context import JobContext
from .errors import JobError
from .kinds_sim import SceneName, load_builtin_scene
from .references import RowId, read_plan_document
from .registry import job_kind
from .scan_resume import ScanProgress, plan_resume
from .stored_files import store_files

PUBLISH_PERIOD_S = 0.04
"""Wall-clock period of ``robot.state`` events [s] (25 Hz)."""
_CSCAN_KINDS = {
    "amplitude": "amplitude",
    "tof": "tof",
    "thickness": "thickness",
    "friction": "friction",
}


class ScanFaults(BaseModel):
    """Simulated faults (for demonstrations and tests)."""

    model_config = ConfigDict(extra="forbid")

    blocked_lasers: list[int] = Field(default_factory=list)
    force_spike: tuple[float, float, float] | None = Field(
        None, description="(t_start_s, duration_s, extra_force_n) added to the F/T reading."
    )


class ScanParams(BaseModel):
    # Unknown params are refused, so a client still sending ``plan`` learns it is gone.
    model_config = ConfigDict(extra="forbid")

    scene: SceneName
    station: int = Field(0, ge=0)
    plan_id: RowId = Field(description="A stored plan (the plan job's result's plan_id).")
    speed: float = Field(0.03, gt=0.0, le=0.1, description="TCP speed [m/s].")
    seed: int = 0
    ut_spacing: float = Field(0.003, gt=0.0, le=0.05, description="UT firing interval [m].")
    faults: ScanFaults | None = None
    part_id: RowId | None = None
    session_id: RowId | None = None
    station_id: RowId | None = None


class ScanStoppedError(JobError):
    """The scan ended with a protective stop (the job fails with this reason)."""


@job_kind("scan", params=ScanParams, moves_robot=True)
def scan_job(ctx: JobContext, params: ScanParams) -> dict[str, Any]:
    """Execute a raster plan as a force-controlled contact scan in the job's cell."""
    from backend.control import ContactScanner, ScanConfig, plan_from_dict, start_configuration

    ctx.report(0.01, stage="loading", message=params.scene)
    with ctx.session_factory() as session:
        doc, plan_id = read_plan_document(session, ctx.store, plan_id=params.plan_id)
    plan = plan_from_dict(doc)
    scene = load_builtin_scene(params.scene, ctx.cell)
    # the robot stands where the capture was taken; the scan starts with the approach
    q0 = start_configuration(plan, scene=scene.name, station=params.station)
    cfg = ScanConfig(speed_m_s=params.speed, ut_spacing_m=params.ut_spacing)
    progress = ScanProgress(ctx, plan_id=plan_id)
    resume = None
    if progress.resuming:
        ctx.report(0.02, stage="resume planning", message="collision model of the plan")
        resume = plan_resume(ctx, progress, plan, lift_gap_m=cfg.lift_gap_m, seed=params.seed)
        # The simulated cell died with the worker: the arm is put at rest where the scan last
        # recorded it durably (docs/jobs.md, "Resuming a scan"), and retracts from there.
        q_last = progress.robot_q
        assert q_last is not None  # resuming means an earlier attempt recorded one
        q0 = q_last
        progress.start_attempt(t_offset_s=resume.recorder.t_offset_s)
    faults = params.faults or ScanFaults()
    cell = ctx.cell.scan_station(
        params.scene,
        params.station,
        q0=q0,
        seed=params.seed,
        blocked_lasers=faults.blocked_lasers,
        force_spike=faults.force_spike,
    )
    if resume is not None:
        cell.restore_robot(q0, force_n=progress.robot_force_n)  # pressed on the part, maybe
    last = [0.0]

    def on_state(s: Any, force_n: float) -> None:
        progress.on_state(s.q, s.t_s, force_n)
        now = time.monotonic()
        if now - last[0] >= PUBLISH_PERIOD_S:
            last[0] = now
            ctx.publish(
                "robot.state",
                {
                    "t": s.t_s,
                    "q": s.q.tolist(),
                    "T_base_tcp": s.T_base_tcp.tolist(),
                    "force_n": force_n,
                },
            )

    def on_progress(i: int, n: int, stage: str) -> None:
        ctx.report(0.05 + 0.8 * i / max(n, 1), stage=stage, message=f"waypoint {i + 1} of {n}")

    scanner = ContactScanner(
        cell.robot,
        cell.lasers,
        cell.probe,
        config=cfg,
        on_progress=on_progress,
        on_state=on_state,
        check=ctx.check_cancelled,
    )
    rows_before = 0 if resume is None else len(resume.recorder)
    result = scanner.run(plan, resume=resume, on_segment=progress.on_segment)
    if resume is not None:
        progress.note_resume(
            {
                "attempt": ctx.attempt,
                "segment": resume.segment,
                "waypoint": resume.first_waypoint,
                "rows_before": rows_before,
                "lift_m": scanner.resume_lift_m,
                "motion": progress.planned_motion,
            }
        )
    ctx.report(0.87, stage="processing")
    with tempfile.TemporaryDirectory() as tmp:
        from backend.reconstruction import write_scan_dir

        extra: dict[str, Any] = {"scene": params.scene, "station": params.station}
        if progress.data["resumes"]:
            extra["resumed"] = progress.data["resumes"]
        out = write_scan_dir(result, tmp, material=cell.material, extra_summary=extra)
        ctx.report(0.95, stage="storing")
        ids = _persist(ctx, params, plan_id, out)
    if result.stop_reason is not None:
        raise ScanStoppedError(
            f"protective stop ({result.stop_reason}): {result.stop_message}; "
            f"scan {ids['scan_id']} keeps the data recorded so far"
        )
    return {**ids, "summary": out.summary, "resumed": progress.data["resumes"]}


def _persist(ctx: JobContext, params: ScanParams, plan_id: str, out: Any) -> dict[str, Any]:
    from backend.db import ScanState, crud

    with ctx.session_factory() as session:
        digests = store_files(session, ctx.store, out.files)
        state = ScanState.completed if out.summary.get("completed") else ScanState.aborted
        scan = crud.create_scan(
            session,
            plan_id=plan_id,
            station_id=params.station_id,
            session_id=params.session_id,
            part_id=params.part_id,
            state=ScanState.running,
            summary={
                k: out.summary.get(k)
                for k in (
                    "coverage_fraction",
                    "force_mean_n",
                    "force_std_n",
                    "probe_offset_std_mm",
                    "stops",
                )
            },
            job_id=ctx.job_id,
        )
        crud.update_scan(
            session,
            scan_id=scan.id,
            state=state,
            telemetry_digest=digests["telemetry.npz"],
            summary_digest=digests["summary.json"],
        )
        cscan_ids = []
        for layer, kind in _CSCAN_KINDS.items():
            stem = f"cscan_{layer}" if layer != "friction" else "friction"
            if f"{stem}.npz" not in digests:
                continue
            row = crud.create_cscan(
                session,
                scan_id=scan.id,
                kind=kind,
                image_digest=digests.get(f"{stem}.png"),
                grid_digest=digests[f"{stem}.npz"],
                meta={"map": out.summary.get("map"), "source": stem},
            )
            cscan_ids.append(row.id)
        twin_id = None
        if "twin.ply" in digests:
            twin = crud.create_twin(
                session,
                scan_id=scan.id,
                ply_digest=digests["twin.ply"],
                glb_digest=digests["twin.glb"],
                metrics=out.summary.get("twin", {}),
                job_id=ctx.job_id,
            )
            twin_id = twin.id
        session.commit()
        return {
            "scan_id": scan.id,
            "cscan_ids": cscan_ids,
            "twin_id": twin_id,
            "artifacts": digests,
        }
