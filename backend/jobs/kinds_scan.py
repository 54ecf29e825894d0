"""The ``scan`` job kind: execute a plan in the simulated (MuJoCo) cell and persist everything.

Params: scene, station, plan (artifact digest, plan id or file path), speed. Progress is
``waypoint i of N`` with the stage; live robot state is published as ``robot.state``
events at about 25 Hz of wall time. Results: a scan row (state ``completed``, or
``aborted`` after a protective stop, with its reason), C-scan rows (amplitude, tof,
friction), a twin row and the artifacts. A protective stop ends the job failed with the
reason, after the data recorded so far has been stored.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path
from typing import Any

from pydantic import BaseModel, Field

from .context import JobContext
from .errors import JobError
from .registry import job_kind

PUBLISH_PERIOD_S = 0.04
"""Wall-clock period of ``robot.state`` events [s] (25 Hz)."""
_MEDIA = {
    ".npz": "application/x-npz",
    ".png": "image/png",
    ".json": "application/json",
    ".ply": "application/x-ply",
    ".glb": "model/gltf-binary",
}
_CSCAN_KINDS = {"amplitude": "amplitude", "tof": "tof", "friction": "friction"}


class ScanFaults(BaseModel):
    """Simulated faults (for demonstrations and tests)."""

    blocked_lasers: list[int] = Field(default_factory=list)
    force_spike: tuple[float, float, float] | None = Field(
        None, description="(t_start_s, duration_s, extra_force_n) added to the F/T reading."
    )


class ScanParams(BaseModel):
    scene: str = Field(min_length=1, description="Built-in scene name or scene file path.")
    station: int = Field(0, ge=0)
    plan: str = Field(min_length=1, description="Plan artifact digest, plan id or plan.json path.")
    speed: float = Field(0.03, gt=0.0, le=0.1, description="TCP speed [m/s].")
    seed: int = 0
    ut_spacing: float = Field(0.003, gt=0.0, le=0.05, description="UT firing interval [m].")
    faults: ScanFaults | None = None
    part_id: str | None = None
    session_id: str | None = None
    station_id: str | None = None


class ScanStoppedError(JobError):
    """The scan ended with a protective stop (the job fails with this reason)."""


def _load_plan_json(ctx: JobContext, ref: str) -> tuple[dict[str, Any], str | None]:
    """Plan document and its plan row id (if it came from one)."""
    from backend.db import crud

    p = Path(ref)
    if p.suffix == ".json" or p.exists():
        try:
            return json.loads(p.read_text()), None
        except (OSError, json.JSONDecodeError) as exc:
            raise JobError(f"cannot read plan file {ref!r}: {exc}") from None
    digest, plan_id = ref, None
    if len(ref) == 32:
        with ctx.session_factory() as session:
            row = crud.get_plan(session, plan_id=ref)
            digest, plan_id = row.plan_digest, row.id
    try:
        with ctx.store.open(digest) as f:
            return json.loads(f.read()), plan_id
    except Exception as exc:  # the store raises its own errors for bad digests
        raise JobError(
            f"plan {ref!r} is neither a file, a plan id nor an artifact: {exc}"
        ) from None


@job_kind("scan", params=ScanParams)
def scan_job(ctx: JobContext, params: ScanParams) -> dict[str, Any]:
    """Execute a raster plan as a force-controlled contact scan in the simulated cell."""
    from backend.control import ContactScanner, ScanConfig, plan_from_dict, start_configuration
    from sim.cell import build_cell
    from sim.faults import Faults
    from sim.scene import load_scene

    ctx.report(0.01, stage="loading", message=params.scene)
    doc, plan_id = _load_plan_json(ctx, params.plan)
    plan = plan_from_dict(doc)
    scene = load_scene(params.scene)
    # the robot stands where the capture was taken; the scan starts with the approach
    q0 = start_configuration(plan, scene=scene.name, station=params.station)
    faults = None
    if params.faults is not None:
        faults = Faults(tuple(params.faults.blocked_lasers), params.faults.force_spike)
    cell = build_cell(scene, params.station, q0=q0, seed=params.seed, faults=faults)
    last = [0.0]

    def on_state(s: Any, force_n: float) -> None:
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

    cfg = ScanConfig(speed_m_s=params.speed, ut_spacing_m=params.ut_spacing)
    scanner = ContactScanner(
        cell.robot,
        cell.lasers,
        cell.probe,
        config=cfg,
        on_progress=on_progress,
        on_state=on_state,
        check=ctx.check_cancelled,
    )
    result = scanner.run(plan)
    ctx.report(0.87, stage="processing")
    with tempfile.TemporaryDirectory() as tmp:
        from backend.reconstruction import write_scan_dir

        out = write_scan_dir(
            result, tmp, extra_summary={"scene": params.scene, "station": params.station}
        )
        ctx.report(0.95, stage="storing")
        ids = _persist(ctx, params, plan_id, out)
    if result.stop_reason is not None:
        raise ScanStoppedError(
            f"protective stop ({result.stop_reason}): {result.stop_message}; "
            f"scan {ids['scan_id']} keeps the data recorded so far"
        )
    return {**ids, "summary": out.summary}


def _persist(ctx: JobContext, params: ScanParams, plan_id: str | None, out: Any) -> dict[str, Any]:
    from backend.db import ScanState, crud

    digests: dict[str, str] = {}
    with ctx.session_factory() as session:
        for name, path in out.files.items():
            info = ctx.store.put_file(path)
            crud.register_artifact(
                session,
                info=info,
                media_type=_MEDIA.get(Path(name).suffix, "application/octet-stream"),
                original_name=name,
            )
            digests[name] = info.digest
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
