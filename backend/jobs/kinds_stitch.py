"""The ``stitch`` job kind: a session's captures → every station's base in one frame.

Reads every capture of the session that names its station, links the stations through the
codes they saw (``backend.stitching``), stores ``stitch.json`` as an artifact with a stitch
result row, and sets each placed station's ``T_world_base`` (the reference station's base
is the world frame); a station the stitch could not place has its old pose cleared.
"""

from __future__ import annotations

import json
from typing import Any, Literal

from pydantic import BaseModel, Field

from .context import JobContext
from .references import RowId
from .registry import job_kind


class StitchParams(BaseModel):
    session_id: RowId = Field(description="The inspection session.")
    code_size_m: float = Field(
        gt=0.0, le=2.0, description="Side of the codes' module grid [m] (hull_section: 0.1212)."
    )
    method: Literal["thesis", "pnp", "plane", "best"] = "best"
    pose_graph: bool = Field(True, description="Refine the spanning tree by the pose graph.")


@job_kind("stitch", params=StitchParams)
def stitch_job(ctx: JobContext, params: StitchParams) -> dict[str, Any]:
    """Place a session's stations in one frame by the QR codes they share."""
    from backend.db import crud
    from backend.stitching import StationCapture, StitchingError, stitch_captures, stitch_document

    from .capture_io import load_capture

    ctx.report(0.02, stage="loading captures")
    with ctx.session_factory() as session:
        crud.get_session(session, session_id=params.session_id)  # 404 for an unknown one
        stations = {s.id: s for s in crud.list_stations(session, session_id=params.session_id)}
        rows, total = crud.list_captures(session, session_id=params.session_id, limit=1000)
        while len(rows) < total:
            more, _ = crud.list_captures(
                session, session_id=params.session_id, offset=len(rows), limit=1000
            )
            if not more:
                break
            rows += more
        rows = sorted(rows, key=lambda r: (r.captured_at, r.id))
        unplaced = [r.id for r in rows if r.station_id is None]
        todo = [(r.id, stations[str(r.station_id)].index) for r in rows if r.station_id]
    captures = []
    for i, (capture_id, index) in enumerate(todo):
        # One short session per capture: progress reports write between them (SQLite).
        with ctx.session_factory() as session:
            cap = load_capture(session, ctx.store, capture_id=capture_id)
        captures.append(
            StationCapture(
                name=capture_id,
                station=str(index),
                rgb=cap.rgb,
                depth_m=cap.depth_m,
                K=cap.intrinsics.K,
                T_base_camera=cap.T_base_camera,
            )
        )
        ctx.report(0.02 + 0.3 * (i + 1) / len(todo), stage="loading captures")
        ctx.check_cancelled()
    if not captures:
        raise StitchingError(
            f"session {params.session_id} has no capture taken from one of its stations"
        )
    ctx.report(0.35, stage="linking stations")
    result = stitch_captures(
        captures, code_size_m=params.code_size_m, method=params.method, pose_graph=params.pose_graph
    )
    ctx.check_cancelled()
    doc = stitch_document(result)
    notes = [f"capture {c} names no station and was left out" for c in unplaced]
    doc = doc.model_copy(update={"notes": [*doc.notes, *notes]})
    data = json.dumps(doc.model_dump(mode="json"), indent=1).encode()
    ctx.report(0.9, stage="storing")
    info = ctx.store.put_bytes(data)
    placed = {s.station: s for s in doc.stations}
    summary = {
        "reference": doc.reference,
        "method": doc.method,
        "optimiser": doc.optimiser,
        "n_links": len(doc.links),
        "n_placed": len(doc.stations),
        "unlinked": [u.stations for u in doc.unlinked],
    }
    with ctx.session_factory() as session:
        crud.register_artifact(
            session, info=info, media_type="application/json", original_name="stitch.json"
        )
        result_row = crud.create_stitch_result(
            session,
            session_id=params.session_id,
            artifact_digest=info.digest,
            summary=summary,
            job_id=ctx.job_id,
        )
        for station in stations.values():
            pose = placed.get(str(station.index))
            crud.set_station_pose(
                session,
                station_id=station.id,
                T_world_base=None if pose is None else pose.T_ref_base,
            )
        session.commit()
        stitch_id = result_row.id
    return {"stitch_id": stitch_id, "stitch_digest": info.digest, **summary}
