"""Parts and their QR markers."""

from __future__ import annotations

from collections.abc import Iterable

import sqlalchemy as sa
from sqlalchemy.orm import Session, selectinload

from ..errors import InvalidRecordError, RecordConflictError, RecordNotFoundError
from ..models import Part, QrMarker
from ._common import get_or_raise, like_pattern, page


def _check_payload(payload: str) -> str:
    if not isinstance(payload, str) or not payload.strip():
        raise InvalidRecordError("a QR payload must be a non-empty string", field="payload")
    if len(payload) > 512:
        raise InvalidRecordError(
            f"a QR payload may have at most 512 characters, got {len(payload)}", field="payload"
        )
    return payload


def create_part(
    session: Session,
    *,
    name: str,
    description: str | None = None,
    payloads: Iterable[str] = (),
) -> Part:
    """Create a part, optionally with QR markers.

    Args:
        name: Human-facing name (1–200 characters).
        description: Free text.
        payloads: QR payloads of markers already stuck on the part.

    Raises:
        InvalidRecordError: Empty or over-long name or payload.
        RecordConflictError: A payload already belongs to a part.
    """
    if not name or not name.strip() or len(name) > 200:
        raise InvalidRecordError("a part name must have 1 to 200 characters", field="name")
    part = Part(name=name, description=description)
    session.add(part)
    session.flush()
    for payload in payloads:
        add_marker(session, part_id=part.id, payload=payload)
    return part


def get_part(session: Session, *, part_id: str) -> Part:
    """The part ``part_id``; raises ``RecordNotFoundError``."""
    return get_or_raise(session, Part, part_id, what="part")


def get_part_by_payload(session: Session, *, payload: str) -> Part:
    """The part carrying the QR code ``payload`` (exact match).

    Raises:
        RecordNotFoundError: No marker has this payload.
    """
    part = session.scalar(
        sa.select(Part)
        .join(QrMarker, QrMarker.part_id == Part.id)
        .where(QrMarker.payload == payload)
    )
    if part is None:
        raise RecordNotFoundError(f"no part carries a QR marker {payload!r}", field="payload")
    return part


def part_ids_by_payload(session: Session, *, payloads: Iterable[str]) -> dict[str, str]:
    """``{payload: part id}`` for the given QR payloads that a registered marker carries."""
    wanted = sorted(set(payloads))
    if not wanted:
        return {}
    rows = session.execute(
        sa.select(QrMarker.payload, QrMarker.part_id).where(QrMarker.payload.in_(wanted))
    )
    return {payload: part_id for payload, part_id in rows}


def get_marker_by_payload(session: Session, *, payload: str) -> QrMarker:
    """The marker with QR ``payload``; raises ``RecordNotFoundError``."""
    marker = session.scalar(sa.select(QrMarker).where(QrMarker.payload == payload))
    if marker is None:
        raise RecordNotFoundError(f"no QR marker {payload!r}", field="payload")
    return marker


def list_parts(
    session: Session, *, search: str | None = None, offset: int = 0, limit: int = 100
) -> tuple[list[Part], int]:
    """Parts, newest first, optionally filtered by a substring of the name or of any payload.

    Args:
        search: Case-insensitive substring; ``%`` and ``_`` match literally.
        offset: Rows to skip.
        limit: Page size, 1–1000.

    Returns:
        ``(parts, count)`` where ``count`` is the number of matches over all pages.
    """
    stmt = sa.select(Part).options(selectinload(Part.markers))
    if search:
        pattern = like_pattern(search)
        by_marker = sa.exists().where(
            QrMarker.part_id == Part.id, QrMarker.payload.ilike(pattern, escape="\\")
        )
        stmt = stmt.where(sa.or_(Part.name.ilike(pattern, escape="\\"), by_marker))
    stmt = stmt.order_by(Part.created_at.desc(), Part.id)
    return page(session, stmt, offset=offset, limit=limit)


def add_marker(
    session: Session,
    *,
    part_id: str,
    payload: str,
    label: str | None = None,
    size_m: float | None = None,
) -> QrMarker:
    """Attach a QR marker to a part.

    Args:
        payload: Decoded QR text, unique across all parts.
        label: Human-facing name of the marker.
        size_m: Printed side length in [m], if known.

    Raises:
        RecordNotFoundError: No such part.
        RecordConflictError: The payload already belongs to this or another part.
    """
    _check_payload(payload)
    if size_m is not None and not size_m > 0:
        raise InvalidRecordError(f"size_m must be positive, got {size_m}", field="size_m")
    get_part(session, part_id=part_id)
    other = session.scalar(sa.select(QrMarker).where(QrMarker.payload == payload))
    if other is not None:
        raise RecordConflictError(
            f"QR payload {payload!r} already belongs to part {other.part_id}", field="payload"
        )
    marker = QrMarker(part_id=part_id, payload=payload, label=label, size_m=size_m)
    try:
        with session.begin_nested():
            session.add(marker)
    except sa.exc.IntegrityError as exc:  # a concurrent writer took the payload
        raise RecordConflictError(
            f"QR payload {payload!r} already belongs to a part", field="payload"
        ) from exc
    return marker


def delete_part(session: Session, *, part_id: str) -> None:
    """Delete a part and, by database cascade, its markers, sessions and results.

    Jobs that named the part keep their row with ``part_id`` cleared. Artifacts stay in the
    store (they are shared by content).
    """
    get_part(session, part_id=part_id)
    session.execute(sa.delete(Part).where(Part.id == part_id))
    session.expire_all()
