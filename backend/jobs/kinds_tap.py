"""The ``tap`` job kind: tap a stored tap-tester plan in the job's cell (``ctx.cell``).

Params: scene (a built-in name), station, plan_id (a stored plan made with the tap tester),
seed, and the optional part, session and station rows. Progress is ``waypoint i of N`` with
the stage; live robot state is published as ``robot.state`` events at about 25 Hz of wall
time. Results: ``taps.npz``, ``indications.json``, ``summary.json`` and the map PNGs as
artifacts; a scan row, one C-scan row per map (``contact_time`` τ and k, ``tap_energy`` E
and E_ε, ``tap_modal`` q and q_full) and the twin of the tapped region with the maps as
layers (:mod:`.tap_store`), and the indications in the result. A plan for another tool or
a grid finer than the tapper footprint fails the job with the reason before the cell is
built; a protective stop fails it after the taps made so far are stored (scan ``aborted``).
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from .context import JobContext
from .errors import JobError
from .kinds_sim import SceneName, load_builtin_scene
from .references import RowId, read_plan_document
from .registry import job_kind
from .tap_store import persist_tap_scan

PUBLISH_PERIOD_S = 0.04
"""Wall-clock period of ``robot.state`` events [s] (25 Hz)."""


class TapParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    scene: SceneName
    station: int = Field(0, ge=0)
    plan_id: RowId = Field(description="A stored plan made with --tool tap_tester.")
    seed: int = 0
    part_id: RowId | None = None
    session_id: RowId | None = None
    station_id: RowId | None = None


class TapStoppedError(JobError):
    """The tap scan ended with a protective stop (the job fails with this reason)."""


@job_kind("tap", params=TapParams, moves_robot=True)
def tap_job(ctx: JobContext, params: TapParams) -> dict[str, Any]:
    """Tap every waypoint of a stored tap plan and store the maps and indications."""
    from backend.control import tap_plan_from_dict

    ctx.report(0.01, stage="loading", message=params.scene)
    with ctx.session_factory() as session:
        doc, plan_id = read_plan_document(session, ctx.store, plan_id=params.plan_id)
    plan = tap_plan_from_dict(doc)  # a UT plan or too fine a grid: refused before anything runs
    load_builtin_scene(params.scene, ctx.cell)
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

    with tempfile.TemporaryDirectory() as tmp:
        run = ctx.cell.tap(
            params.scene,
            params.station,
            doc,
            Path(tmp),
            seed=params.seed,
            on_progress=on_progress,
            on_state=on_state,
            check=ctx.check_cancelled,
        )
        ctx.report(0.9, stage="storing")
        ids = persist_tap_scan(
            ctx.session_factory,
            ctx.store,
            run.files,
            run.summary,
            plan_id=plan_id,
            job_id=ctx.job_id,
            station_id=params.station_id,
            session_id=params.session_id,
            part_id=params.part_id,
        )
        indications = (
            json.loads(run.files["indications.json"].read_text())["indications"]
            if ("indications.json" in run.files)
            else []
        )
    if not run.result.completed:
        raise TapStoppedError(
            f"protective stop ({run.result.stop_reason}): {run.result.stop_message}; "
            f"{len(run.result.taps)} of {len(plan)} taps stored in scan {ids['scan_id']}"
        )
    return {
        "plan_id": plan_id,
        "summary": run.summary,
        "indications": indications,
        **ids,
    }
