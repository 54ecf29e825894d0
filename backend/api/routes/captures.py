"""Captures: upload in the capture format, or take one in the simulated cell."""

from __future__ import annotations

import io
import zipfile
from typing import Annotated

from fastapi import APIRouter, File, Form, Query, UploadFile
from fastapi.responses import Response

from backend.api.auth import OperatorDep, recorded_name
from backend.api.deps import IdPath, IdQuery, OffsetQuery, ServicesDep, SessionDep
from backend.api.schemas import IdStr
from backend.api.schemas.captures import CapturePublic, CapturesPublic, SimulatedCaptureCreate
from backend.api.schemas.problems import binary_response, problem_responses
from backend.db import crud
from backend.jobs import capture_files, save_capture_files
from backend.jobs import service as job_service
from backend.storage import ArtifactTooLargeError

router = APIRouter(prefix="/captures", tags=["captures"])

CHUNK = 1 << 20


def _read_limited(upload: UploadFile, limit: int, field: str) -> bytes:
    """The upload's bytes, refusing more than ``limit`` without reading it all."""
    buf = bytearray()
    while chunk := upload.file.read(CHUNK):
        buf += chunk
        if len(buf) > limit:
            raise ArtifactTooLargeError(
                f"{field} is larger than the upload limit of {limit} bytes", max_bytes=limit
            )
    return bytes(buf)


@router.post("", status_code=201, responses=problem_responses(409))
def upload_capture(
    services: ServicesDep,
    session: SessionDep,
    who: OperatorDep,
    rgb: Annotated[UploadFile, File(description="rgb.png: 8-bit RGB")],
    depth: Annotated[UploadFile, File(description="depth.png: 16-bit depth units")],
    camera: Annotated[UploadFile, File(description="camera.json")],
    part_id: Annotated[IdStr | None, Form()] = None,
    session_id: Annotated[IdStr | None, Form()] = None,
    station_id: Annotated[IdStr | None, Form()] = None,
) -> CapturePublic:
    """Upload a capture in the format of docs/capture-format.md (multipart).

    Every file is validated before anything is stored: a truncated PNG, a depth image of
    the wrong dtype or size, bad intrinsics or a non-rigid pose give a 422 naming the field;
    an unknown part, session or station is a 404, a station of another session a 409, and
    none of them leaves a file in the store.
    """
    limit = services.settings.max_upload_bytes
    files = {
        "rgb.png": _read_limited(rgb, limit, "rgb"),
        "depth.png": _read_limited(depth, limit, "depth"),
        "camera.json": _read_limited(camera, limit, "camera"),
    }
    row = save_capture_files(
        session,
        services.store,
        files,
        source="upload",
        part_id=part_id,
        session_id=session_id,
        station_id=station_id,
    )
    row.created_by = recorded_name(who)
    session.commit()
    return CapturePublic.model_validate(row)


@router.post("/simulate", status_code=202)
def simulate_capture(
    body: SimulatedCaptureCreate, services: ServicesDep, session: SessionDep, who: OperatorDep
) -> dict[str, str]:
    """Take a capture in the simulated cell; returns the ``sim.capture`` job to follow."""
    job = job_service.submit(
        session,
        kind="sim.capture",
        params=body.model_dump(),
        part_id=body.part_id,
        settings=services.settings,
        created_by=recorded_name(who),
    )
    session.commit()
    services.jobs.enqueue(job.id)
    return {"job_id": job.id, "events": f"/api/v1/jobs/{job.id}/events"}


@router.get("")
def list_captures(
    session: SessionDep,
    part_id: IdQuery = None,
    session_id: IdQuery = None,
    offset: OffsetQuery = 0,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
) -> CapturesPublic:
    rows, count = crud.list_captures(
        session, part_id=part_id, session_id=session_id, offset=offset, limit=limit
    )
    return CapturesPublic(data=[CapturePublic.model_validate(r) for r in rows], count=count)


@router.get("/{capture_id}")
def get_capture(capture_id: IdPath, session: SessionDep) -> CapturePublic:
    return CapturePublic.model_validate(crud.get_capture(session, capture_id=capture_id))


@router.get(
    "/{capture_id}/files.zip",
    response_class=Response,
    responses={200: binary_response("application/zip", description="The capture, zipped.")},
)
def download_capture(capture_id: IdPath, services: ServicesDep, session: SessionDep) -> Response:
    """The capture in the capture format, zipped (rgb.png, depth.png, camera.json)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as zf:
        for name, data in capture_files(session, services.store, capture_id=capture_id).items():
            zf.writestr(name, data)
    return Response(
        buf.getvalue(),
        media_type="application/zip",
        headers={"Content-Disposition": f'attachment; filename="capture-{capture_id}.zip"'},
    )
