"""Inspection reports: ``/api/v1/scans/{id}/report.html`` and ``/api/v1/sessions/{id}/report.html``.

The stored files of each scan are laid out as a scan directory (links into the artifact
store, :func:`backend.api.routes.exports.layout_scan_dir`) and the report is built from them
with what the database knows: the part, its QR codes, the operator and the dates
(docs/report.md). The page is self-contained and runs no script; it is sent with a
Content-Security-Policy that allows only its own styles and images.
"""

from __future__ import annotations

import contextlib
import json
import shutil
import tempfile
from pathlib import Path
from typing import Any

from fastapi import APIRouter
from fastapi.responses import HTMLResponse
from sqlalchemy.orm import Session

from backend.api.deps import IdPath, ServicesDep, SessionDep
from backend.api.schemas.problems import problem_responses
from backend.core.errors import ConflictError, NotFoundError
from backend.db import Job, Part, ScanState, crud
from backend.report import REPORT_CSP, ReportMeta, StationScan, scan_report, session_report
from backend.storage import ArtifactStore

from .exports import layout_scan_dir, scan_artifacts

router = APIRouter(tags=["reports"])

HEADERS = {
    "Content-Security-Policy": REPORT_CSP,
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "same-origin",
}
SCANS_PER_SESSION = 1000
"""Scans of a session looked through for each station's newest completed one."""


def _part_meta(part: Part | None) -> dict[str, Any]:
    if part is None:
        return {}
    return {
        "part_name": part.name,
        "part_id": part.id,
        "qr_payloads": tuple(m.payload for m in part.markers),
    }


def _scan_dir(
    session: Session, store: ArtifactStore, scan_id: str, d: Path
) -> tuple[Path, dict[str, str]]:
    """The scan's stored files as a directory ``d`` and their digests (name → sha256);
    NotFoundError without a summary."""
    files = scan_artifacts(session, scan_id)
    if "summary.json" not in files:
        raise NotFoundError(f"scan {scan_id} has no stored results to report", field="scan_id")
    d.mkdir(parents=True)
    layout_scan_dir(store, files, d)
    return d, files


@router.get(
    "/scans/{scan_id}/report.html",
    response_class=HTMLResponse,
    responses=problem_responses(404, 422),
)
def scan_report_page(scan_id: IdPath, services: ServicesDep, session: SessionDep) -> HTMLResponse:
    """The scan's inspection report: part and QR, date, operator, probe, gain and gates,
    coverage and gaps, each map on its scale, the indications, a twin view and the files
    (with the gates of the newest regate, if any). Printable to PDF from the browser."""
    scan = crud.get_scan(session, scan_id=scan_id)
    insp = crud.get_session(session, session_id=scan.session_id) if scan.session_id else None
    station = crud.get_station(session, station_id=scan.station_id) if scan.station_id else None
    job = session.get(Job, scan.job_id) if scan.job_id else None
    part = crud.get_part(session, part_id=scan.part_id) if scan.part_id else None
    meta = ReportMeta(
        **_part_meta(part),
        operator=(insp.operator if insp else None) or (job.created_by if job else None),
        scan_id=scan.id,
        job_id=scan.job_id,
        session_id=scan.session_id,
        station=str(station.index) if station is not None else None,
        scanned_at=scan.finished_at or scan.started_at or scan.created_at,
        notes=insp.notes if insp else None,
    )
    tmp = Path(tempfile.mkdtemp(prefix="report-"))
    try:
        d, digests = _scan_dir(session, services.store, scan_id, tmp / "scan")
        html = scan_report(d, meta, digests=digests)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return HTMLResponse(html, headers=HEADERS)


@router.get(
    "/sessions/{session_id}/report.html",
    response_class=HTMLResponse,
    responses=problem_responses(404, 409, 422),
)
def session_report_page(
    session_id: IdPath, services: ServicesDep, session: SessionDep
) -> HTMLResponse:
    """The session's inspection report: its stations in the stitch's frame, the links, the
    hull twin, then each station's newest completed scan (coverage, maps, indications)."""
    insp = crud.get_session(session, session_id=session_id)
    part = crud.get_part(session, part_id=insp.part_id) if insp.part_id else None
    stations = crud.list_stations(session, session_id=session_id)
    scans, _ = crud.list_scans(session, session_id=session_id, limit=SCANS_PER_SESSION)
    newest: dict[str, str] = {}
    for scan in scans:  # newest first
        if scan.station_id and scan.state == ScanState.completed:
            newest.setdefault(scan.station_id, scan.id)
    stitch_row = crud.latest_stitch_result(session, session_id=session_id)
    twins, _ = crud.list_twins(session, session_id=session_id, limit=SCANS_PER_SESSION)
    hull = next((t for t in twins if t.scan_id is None and t.ply_digest), None)
    meta = ReportMeta(
        **_part_meta(part), operator=insp.operator, session_id=insp.id, notes=insp.notes
    )
    tmp = Path(tempfile.mkdtemp(prefix="report-"))
    try:
        entries = []
        for st in stations:
            scan_id = newest.get(st.id)
            entry = StationScan(str(st.index), None, scan_id)
            if scan_id is not None:
                with contextlib.suppress(NotFoundError):  # a scan row without stored files
                    d, digests = _scan_dir(session, services.store, scan_id, tmp / st.id)
                    entry = StationScan(str(st.index), d, scan_id, digests)
            entries.append(entry)
        stitch = None
        if stitch_row is not None:
            try:
                stitch = json.loads(services.store.read_bytes(stitch_row.artifact_digest))
            except ValueError as exc:
                raise ConflictError(
                    f"the session's stitch result {stitch_row.id} does not name a stitch.json "
                    f"document: {exc}"
                ) from exc
            if not isinstance(stitch, dict):
                raise ConflictError(
                    f"the session's stitch result {stitch_row.id} is not a JSON object"
                )
        html = session_report(
            meta,
            entries,
            stitch=stitch,
            hull_ply=services.store.path(hull.ply_digest) if hull and hull.ply_digest else None,
            hull_metrics=hull.metrics if hull else None,
            started=insp.started_at,
            finished=insp.finished_at,
        )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return HTMLResponse(html, headers=HEADERS)
