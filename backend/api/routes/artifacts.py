"""Artifacts: download (streamed) and upload of content-addressed blobs."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, File, UploadFile
from fastapi.responses import StreamingResponse

from backend.api.deps import ServicesDep, SessionDep, WriteAuth
from backend.api.schemas.captures import ArtifactPublic
from backend.db import crud
from backend.storage import validate_digest

router = APIRouter(prefix="/artifacts", tags=["artifacts"])


@router.post("", status_code=201, dependencies=[WriteAuth])
def upload_artifact(
    services: ServicesDep, session: SessionDep, file: Annotated[UploadFile, File()]
) -> ArtifactPublic:
    """Store a blob (streamed, size-limited); uploading the same bytes again is a no-op."""
    info = services.store.put_stream(file.file, max_bytes=services.settings.max_upload_bytes)
    row = crud.register_artifact(
        session,
        info=info,
        media_type=file.content_type or "application/octet-stream",
        original_name=(file.filename or None) and file.filename[-255:],
    )
    session.commit()
    return ArtifactPublic.model_validate(row)


@router.get("/{digest}/meta")
def artifact_meta(digest: str, session: SessionDep) -> ArtifactPublic:
    return ArtifactPublic.model_validate(crud.get_artifact(session, digest=validate_digest(digest)))


@router.get("/{digest}", response_class=StreamingResponse)
def download_artifact(digest: str, services: ServicesDep, session: SessionDep) -> StreamingResponse:
    """The blob's bytes, streamed, with its media type.

    The name must be a sha256 digest (64 lowercase hex); anything else, such as a path, is a
    422 and never reaches the file system.
    """
    row = crud.get_artifact(session, digest=validate_digest(digest))
    headers = {"ETag": f'"{row.digest}"', "Cache-Control": "public, max-age=31536000, immutable"}
    if row.original_name:
        headers["Content-Disposition"] = f'inline; filename="{row.original_name}"'
    return StreamingResponse(
        services.store.iter_chunks(row.digest), media_type=row.media_type, headers=headers
    )
