"""Artifacts: download (streamed) and upload of content-addressed blobs.

What a download may be served as is fixed here (:data:`SERVED_MEDIA_TYPES`): a stored media
type outside the list (HTML, SVG, scripts, anything a client named) goes out as
``application/octet-stream``, as an attachment, so nothing uploaded renders or runs on the
service's origin.
"""

from __future__ import annotations

import re
from typing import Annotated
from urllib.parse import quote

from fastapi import APIRouter, File, UploadFile
from fastapi.responses import StreamingResponse

from backend.api.deps import ServicesDep, SessionDep, WriteAuth
from backend.api.schemas.captures import ArtifactPublic
from backend.api.schemas.constraints import column_length, text_problem
from backend.api.schemas.problems import binary_response
from backend.core.errors import InvalidInputError
from backend.db import crud
from backend.storage import validate_digest

router = APIRouter(prefix="/artifacts", tags=["artifacts"])

DOWNLOAD_TYPE = "application/octet-stream"
SERVED_MEDIA_TYPES = frozenset(
    {
        "application/json",
        DOWNLOAD_TYPE,
        "application/x-npz",
        "application/x-ply",
        "application/zip",
        "image/jpeg",
        "image/png",
        "model/gltf-binary",
        "text/csv",
        "text/plain",
    }
)
"""The only Content-Types an artifact is served with; any other stored media type is served
as :data:`DOWNLOAD_TYPE`."""
INLINE_MEDIA_TYPES = SERVED_MEDIA_TYPES - {DOWNLOAD_TYPE}
"""Served types a browser may show in place; the rest (and every unlisted one) is an
``attachment``."""


def served_media_type(media_type: str) -> str:
    """The Content-Type an artifact stored as ``media_type`` is served with: its type (without
    parameters, lower case) if :data:`SERVED_MEDIA_TYPES` holds it, else :data:`DOWNLOAD_TYPE`."""
    base = media_type.split(";")[0].strip().lower()
    return base if base in SERVED_MEDIA_TYPES else DOWNLOAD_TYPE


def content_disposition(media_type: str, name: str | None) -> str:
    """``Content-Disposition`` for an artifact (RFC 6266): ``inline`` for the media types of
    :data:`INLINE_MEDIA_TYPES`, else ``attachment``; the name as an ASCII ``filename`` and,
    when it is not plain ASCII, as UTF-8 ``filename*`` (RFC 5987)."""
    kind = "inline" if served_media_type(media_type) in INLINE_MEDIA_TYPES else "attachment"
    if not name:
        return kind
    ascii_name = re.sub(r'[^\x20-\x7e]|["\\]', "_", name)
    header = f'{kind}; filename="{ascii_name}"'
    if ascii_name != name:
        header += f"; filename*=UTF-8''{quote(name, safe='')}"
    return header


MEDIA_TYPE_LENGTH = column_length("artifacts", "media_type")
NAME_LENGTH = column_length("artifacts", "original_name")


def upload_labels(file: UploadFile) -> tuple[str, str | None]:
    """The upload's media type and name as stored: the name's last :data:`NAME_LENGTH`
    characters; checked before any byte is stored, so a bad label leaves no file behind.

    Raises:
        InvalidInputError: The media type is longer than its column, or either holds
            text the databases cannot store (NUL).
    """
    media_type = file.content_type or "application/octet-stream"
    if len(media_type) > MEDIA_TYPE_LENGTH:
        raise InvalidInputError(
            f"the file's content type is {len(media_type)} characters long; "
            f"at most {MEDIA_TYPE_LENGTH} are allowed",
            field="file.content_type",
        )
    name = file.filename[-NAME_LENGTH:] if file.filename else None
    for label, value in (("content_type", media_type), ("filename", name)):
        problem = text_problem(value) if value else None
        if problem is not None:
            raise InvalidInputError(f"the file's {label} {problem}", field=f"file.{label}")
    return media_type, name


@router.post("", status_code=201, dependencies=[WriteAuth])
def upload_artifact(
    services: ServicesDep, session: SessionDep, file: Annotated[UploadFile, File()]
) -> ArtifactPublic:
    """Store a blob (streamed, size-limited); uploading the same bytes again is a no-op."""
    media_type, name = upload_labels(file)
    info = services.store.put_stream(file.file, max_bytes=services.settings.max_upload_bytes)
    row = crud.register_artifact(session, info=info, media_type=media_type, original_name=name)
    session.commit()
    return ArtifactPublic.model_validate(row)


@router.get("/{digest}/meta")
def artifact_meta(digest: str, session: SessionDep) -> ArtifactPublic:
    return ArtifactPublic.model_validate(crud.get_artifact(session, digest=validate_digest(digest)))


@router.get(
    "/{digest}",
    response_class=StreamingResponse,
    responses={200: binary_response(*sorted(SERVED_MEDIA_TYPES))},
)
def download_artifact(digest: str, services: ServicesDep, session: SessionDep) -> StreamingResponse:
    """The blob's bytes, streamed, with its media type if that is a served one.

    The name must be a sha256 digest (64 lowercase hex); anything else, such as a path, is a
    422 and never reaches the file system. Only the media types of
    :data:`SERVED_MEDIA_TYPES` are sent as such (any other as ``application/octet-stream``),
    only :data:`INLINE_MEDIA_TYPES` inline, and nothing is sniffed or run as a page.
    """
    row = crud.get_artifact(session, digest=validate_digest(digest))
    headers = {
        "ETag": f'"{row.digest}"',
        "Cache-Control": "public, max-age=31536000, immutable",
        "Content-Disposition": content_disposition(row.media_type, row.original_name),
        "X-Content-Type-Options": "nosniff",
        "Content-Security-Policy": "sandbox",
    }
    return StreamingResponse(
        services.store.iter_chunks(row.digest),
        media_type=served_media_type(row.media_type),
        headers=headers,
    )
