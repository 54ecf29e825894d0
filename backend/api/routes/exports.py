"""``/api/v1/scans/{scan_id}/export.nde``: a scan's A-scans and C-scans as an Open NDE file.

A scan row links its telemetry and summary only; the other files of its scan directory
(``ascans.npz``, the C-scan grids, the friction maps) are artifacts listed by name in the
scan job's result (``result.artifacts``). The export lays them out as a scan directory (links
into the artifact store), runs :func:`backend.ndt.export_nde` and sends the file, which is
removed once sent. docs/nde-export.md describes the file.
"""

from __future__ import annotations

import contextlib
import shutil
import tempfile
from pathlib import Path
from typing import Any

from fastapi import APIRouter
from fastapi.responses import FileResponse
from sqlalchemy.orm import Session
from starlette.background import BackgroundTask

from backend.api.deps import IdPath, ServicesDep, SessionDep
from backend.api.schemas.problems import binary_response
from backend.core.errors import NotFoundError
from backend.db import JobState, crud
from backend.jobs import JobNotFoundError, get_job, list_jobs
from backend.ndt import export_nde
from backend.storage import ArtifactStore

router = APIRouter(prefix="/scans", tags=["exports"])

NDE_MEDIA_TYPE = "application/octet-stream"
REQUIRED = ("ascans.npz", "cscan_amplitude.npz", "cscan_backwall.npz", "cscan_tof.npz")
REGATES_SEARCHED = 1000
"""Newest successful regate jobs looked through for a scan's latest gates."""
OPTIONAL = ("cscan_offset.npz", "friction.npz", "friction_relative.npz", "summary.json")


def scan_artifacts(session: Session, scan_id: str) -> dict[str, str]:
    """Name → artifact digest of every file of the scan's directory that was stored: its
    summary and the scan job's files, overlaid by those of the newest successful ``regate``
    of the scan (its maps, gates and indications replace the scan's).

    Raises:
        RecordNotFoundError: No scan ``scan_id``.
    """
    scan = crud.get_scan(session, scan_id=scan_id)
    files: dict[str, str] = {}
    if scan.summary_digest:
        files["summary.json"] = scan.summary_digest
    results: list[Any] = []
    if scan.job_id is not None:
        with contextlib.suppress(JobNotFoundError):  # a scan row outlives its job
            results.append(get_job(session, job_id=scan.job_id).result)
    regates, _ = list_jobs(session, kind="regate", state=JobState.succeeded, limit=REGATES_SEARCHED)
    latest = next((j for j in regates if (j.params or {}).get("scan_id") == scan_id), None)
    if latest is not None:
        results.append(latest.result)
    for result in results:
        stored = result.get("artifacts") if isinstance(result, dict) else None
        if isinstance(stored, dict):
            files |= {
                name: digest
                for name, digest in stored.items()
                if isinstance(name, str) and isinstance(digest, str) and name == Path(name).name
            }
    return files


def scan_files(session: Session, scan_id: str) -> dict[str, str]:
    """Name → artifact digest of the scan-directory files an export reads.

    Raises:
        RecordNotFoundError: No scan ``scan_id``.
        NotFoundError: The scan has no stored A-scans or lacks a C-scan grid.
    """
    stored = scan_artifacts(session, scan_id)
    files = {n: stored[n] for n in (*REQUIRED, *OPTIONAL) if n in stored}
    if "ascans.npz" not in files:
        raise NotFoundError(
            f"scan {scan_id} has no stored A-scans (ascans.npz): only a scan whose job "
            "stored its UT data can be exported",
            field="scan_id",
        )
    missing = [n for n in REQUIRED if n not in files]
    if missing:
        raise NotFoundError(f"scan {scan_id} lacks {', '.join(missing)}", field="scan_id")
    return files


def layout_scan_dir(store: ArtifactStore, files: dict[str, str], d: Path) -> None:
    """Lay stored files out as a scan directory ``d`` (links into the store)."""
    for name, digest in files.items():
        if not store.exists(digest):
            raise NotFoundError(f"artifact {digest} ({name}) is not in the store")
        (d / name).symlink_to(store.path(digest))


@router.get(
    "/{scan_id}/export.nde",
    response_class=FileResponse,
    responses={200: binary_response(NDE_MEDIA_TYPE)},
)
def export_scan_nde(scan_id: IdPath, services: ServicesDep, session: SessionDep) -> FileResponse:
    """The scan as an Open NDE 4.3.0 file (HDF5): RF A-scans on the C-scan grid, the
    defect-gate, back-wall and first-echo C-scans, probe, wedge, specimen and gates in the
    Setup, poses and friction under ``/Private``. 404 when the scan has no stored A-scans."""
    files = scan_files(session, scan_id)
    tmp = Path(tempfile.mkdtemp(prefix="nde-export-"))
    try:
        scan_dir = tmp / "scan"
        scan_dir.mkdir()
        layout_scan_dir(services.store, files, scan_dir)
        out = export_nde(scan_dir, tmp / "scan.nde").path
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return FileResponse(
        out,
        media_type=NDE_MEDIA_TYPE,
        filename=f"scan-{scan_id}.nde",
        headers={"X-Content-Type-Options": "nosniff"},
        background=BackgroundTask(shutil.rmtree, tmp, ignore_errors=True),
    )
