"""The ``hull_twin`` job kind: a stitched session's scan twins → one twin of the whole hull.

Takes the session's latest stitch result, and per placed station its newest completed scan
that has a twin; merges them in the stitch's reference frame
(``backend.reconstruction.merge_twins``) and stores ``hull_twin.ply``/``.glb`` as a twin of
the session, with the areas (scanned, not scanned, per station, scanned twice) as metrics.
Placed stations without a scanned twin are named in the result.
"""

from __future__ import annotations

import tempfile
from typing import Any

import numpy as np
from pydantic import BaseModel, Field

from .context import JobContext
from .references import RowId
from .registry import job_kind


class HullTwinParams(BaseModel):
    session_id: RowId = Field(description="A stitched session.")


@job_kind("hull_twin", params=HullTwinParams)
def hull_twin_job(ctx: JobContext, params: HullTwinParams) -> dict[str, Any]:
    """Merge a stitched session's station twins into one hull twin."""
    from backend.db import ScanState, crud
    from backend.formats import StitchDocument
    from backend.reconstruction import ReconstructionError, StationTwin, load_twin, merge_twins

    ctx.report(0.02, stage="loading the stitch")
    with ctx.session_factory() as session:
        crud.get_session(session, session_id=params.session_id)
        result = crud.latest_stitch_result(session, session_id=params.session_id)
        if result is None:
            raise ReconstructionError(
                f"session {params.session_id} has not been stitched yet: run a stitch job first"
            )
        doc = StitchDocument.model_validate_json(
            ctx.store.path(result.artifact_digest).read_bytes()
        )
        name_of = {
            s.id: str(s.index) for s in crud.list_stations(session, session_id=params.session_id)
        }
        scans, _ = crud.list_scans(session, session_id=params.session_id, limit=1000)
        twins, _ = crud.list_twins(session, session_id=params.session_id, limit=1000)
        twin_of_scan = {t.scan_id: t.ply_digest for t in twins if t.scan_id and t.ply_digest}
        chosen: dict[str, str] = {}
        for scan in scans:  # newest first
            name = name_of.get(str(scan.station_id))
            digest = twin_of_scan.get(scan.id)
            if name is None or digest is None or scan.state != ScanState.completed:
                continue
            chosen.setdefault(name, digest)
    placed = {s.station: np.asarray(s.T_ref_base, dtype=np.float64) for s in doc.stations}
    missing = sorted(set(placed) - set(chosen))
    parts = []
    for i, name in enumerate(sorted(set(placed) & set(chosen))):
        parts.append(StationTwin(name, load_twin(ctx.store.path(chosen[name])), placed[name]))
        ctx.report(0.05 + 0.4 * (i + 1) / len(placed), stage="loading station twins")
        ctx.check_cancelled()
    if not parts:
        raise ReconstructionError(
            f"no placed station of session {params.session_id} has a completed scan with a twin"
        )
    ctx.report(0.5, stage="merging")
    hull = merge_twins(parts)
    ctx.check_cancelled()
    ctx.report(0.9, stage="storing")
    with tempfile.TemporaryDirectory() as tmp:
        ply_path, glb_path = hull.twin.export(tmp, stem="hull_twin")
        ply = ctx.store.put_bytes(ply_path.read_bytes())
        glb = ctx.store.put_bytes(glb_path.read_bytes())
    metrics = {
        "stitch_id": result.id,
        "reference": doc.reference,
        "stations": hull.stations,
        "stations_without_scan": missing,
        "area_m2": hull.area_m2,
        "overlap_m2": hull.overlap_m2,
        "vertices": len(hull.twin.mesh.vertices),
        "triangles": len(hull.twin.mesh.faces),
    }
    with ctx.session_factory() as session:
        crud.register_artifact(
            session, info=ply, media_type="application/x-ply", original_name="hull_twin.ply"
        )
        crud.register_artifact(
            session, info=glb, media_type="model/gltf-binary", original_name="hull_twin.glb"
        )
        row = crud.create_twin(
            session,
            session_id=params.session_id,
            ply_digest=ply.digest,
            glb_digest=glb.digest,
            metrics=metrics,
            job_id=ctx.job_id,
        )
        session.commit()
        twin_id = row.id
    return {"twin_id": twin_id, "ply_digest": ply.digest, "glb_digest": glb.digest, **metrics}
