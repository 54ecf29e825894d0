"""Artifact rows: the database's record of what the artifact store holds."""

from __future__ import annotations

import sqlalchemy as sa
from sqlalchemy.orm import Session

from backend.storage import ArtifactInfo, InvalidDigestError, validate_digest

from ..errors import InvalidRecordError, RecordConflictError
from ..models import Artifact
from ._common import get_or_raise


def register_artifact(
    session: Session,
    *,
    info: ArtifactInfo,
    media_type: str = "application/octet-stream",
    original_name: str | None = None,
) -> Artifact:
    """Record a stored artifact; registering the same digest again returns the existing row.

    Safe against a concurrent registration of the same digest (the loser re-reads the row).

    Args:
        info: Digest and size from :meth:`backend.storage.ArtifactStore.put_stream`.
        media_type: MIME type of the bytes (``image/png``, ``application/x-npz`` ...).
        original_name: The uploaded file's name, if any (kept for downloads).

    Raises:
        InvalidRecordError: ``info.digest`` is not a sha256 hex digest, or the size is negative.
        RecordConflictError: The digest is registered with a different size (corruption).
    """
    try:
        digest = validate_digest(info.digest)
    except InvalidDigestError as exc:
        raise InvalidRecordError(exc.message, field="digest") from exc
    if info.size_bytes < 0:
        raise InvalidRecordError(f"size_bytes must be >= 0, got {info.size_bytes}", field="size")
    existing = session.get(Artifact, digest)
    if existing is None:
        row = Artifact(
            digest=digest,
            size_bytes=info.size_bytes,
            media_type=media_type,
            original_name=original_name,
        )
        try:
            with session.begin_nested():
                session.add(row)
        except sa.exc.IntegrityError:
            existing = session.get(Artifact, digest, populate_existing=True)
            if existing is None:
                raise
        else:
            return row
    if existing.size_bytes != info.size_bytes:
        raise RecordConflictError(
            f"artifact {digest} is registered with {existing.size_bytes} bytes, not "
            f"{info.size_bytes}; the same digest cannot have two sizes",
            field="size_bytes",
        )
    return existing


def get_artifact(session: Session, *, digest: str) -> Artifact:
    """The artifact row for ``digest``; raises ``RecordNotFoundError`` if unregistered."""
    return get_or_raise(session, Artifact, digest, what="artifact")
