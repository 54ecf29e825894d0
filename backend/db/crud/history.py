"""A part's inspection history: everything recorded about it, in time order."""

from __future__ import annotations

import enum
from collections.abc import Callable, Collection
from dataclasses import dataclass, field
from datetime import datetime
from operator import attrgetter
from typing import Any, Literal, get_args

import sqlalchemy as sa
from sqlalchemy.orm import Session

from ..errors import InvalidRecordError
from ..models import Base, Capture, CScan, InspectionSession, Plan, Scan, StitchResult, Twin
from .parts import get_part, get_part_by_payload

HistoryKind = Literal["session", "capture", "plan", "scan", "cscan", "stitch", "twin"]
HISTORY_KINDS: tuple[HistoryKind, ...] = get_args(HistoryKind)


@dataclass(frozen=True)
class HistoryEntry:
    """One event in a part's history.

    Attributes:
        kind: What happened.
        id: The row's id (look it up with the matching ``get_*`` function).
        at: When it happened (UTC): a session's or scan's start, a capture's shot, else the
            row's creation.
        session_id: The inspection session it belongs to, if any.
        title: One-line human-facing description.
        detail: A few of the row's values (digests, state, summary numbers).
    """

    kind: HistoryKind
    id: str
    at: datetime
    session_id: str | None
    title: str
    detail: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class _Source:
    """How rows of one model become history entries.

    Attributes:
        model: The table.
        title: One-line description of a row.
        detail: Attribute names copied into ``HistoryEntry.detail`` (enums as their value).
        at: When a row's event happened; its creation time unless given.
    """

    model: type[Base]
    title: Callable[[Any], str]
    detail: tuple[str, ...]
    at: Callable[[Any], datetime] = attrgetter("created_at")


_SOURCES: dict[HistoryKind, _Source] = {
    "session": _Source(
        InspectionSession,
        lambda r: f"inspection session{f' by {r.operator}' if r.operator else ''}",
        ("operator", "notes", "finished_at"),
        at=attrgetter("started_at"),
    ),
    "capture": _Source(
        Capture,
        lambda r: f"RGB-D capture ({r.source.value})",
        ("rgb_digest", "depth_digest", "station_id"),
        at=attrgetter("captured_at"),
    ),
    "plan": _Source(
        Plan,
        lambda r: f"scan plan, {r.n_waypoints} waypoints",
        ("capture_id", "plan_digest", "path_length_m"),
    ),
    "scan": _Source(
        Scan,
        lambda r: f"scan {r.state.value}",
        ("plan_id", "state", "summary"),
        at=lambda r: r.started_at or r.created_at,
    ),
    "cscan": _Source(
        CScan, lambda r: f"{r.kind.value} C-scan", ("scan_id", "kind", "image_digest")
    ),
    "stitch": _Source(StitchResult, lambda r: "stations stitched", ("artifact_digest", "summary")),
    "twin": _Source(
        Twin,
        lambda r: f"digital twin of the {'scan' if r.scan_id else 'session'}",
        ("scan_id", "job_id", "ply_digest", "glb_digest", "metrics"),
    ),
}


def _entry(kind: HistoryKind, row: Any) -> HistoryEntry:
    source = _SOURCES[kind]
    detail = {}
    for name in source.detail:
        value = getattr(row, name)
        detail[name] = value.value if isinstance(value, enum.Enum) else value
    return HistoryEntry(
        kind=kind,
        id=row.id,
        at=source.at(row),
        # a session is its own session; every other row points at one
        session_id=row.id if isinstance(row, InspectionSession) else row.session_id,
        title=source.title(row),
        detail=detail,
    )


def part_history(
    session: Session, *, part_id: str, kinds: Collection[HistoryKind] | None = None
) -> list[HistoryEntry]:
    """Every session, capture, plan, scan, C-scan, stitch result and twin of a part.

    Args:
        part_id: The part.
        kinds: Only these kinds (default: all of :data:`HISTORY_KINDS`).

    Returns:
        Entries sorted by time ``at``; at equal times in workflow order (session, capture,
        plan, scan, C-scan, stitch, twin).

    Raises:
        RecordNotFoundError: No such part.
        InvalidRecordError: An unknown kind.
    """
    get_part(session, part_id=part_id)
    wanted = HISTORY_KINDS if kinds is None else tuple(kinds)
    unknown = [k for k in wanted if k not in _SOURCES]
    if unknown:
        raise InvalidRecordError(
            f"unknown history kinds {unknown}; allowed are {list(HISTORY_KINDS)}", field="kinds"
        )
    entries: list[HistoryEntry] = []
    for kind in wanted:
        model = _SOURCES[kind].model
        column = model.__table__.c.part_id
        entries.extend(
            _entry(kind, r) for r in session.scalars(sa.select(model).where(column == part_id))
        )
    rank = {k: i for i, k in enumerate(HISTORY_KINDS)}
    entries.sort(key=lambda e: (e.at, rank[e.kind], e.id))
    return entries


def part_history_by_payload(
    session: Session, *, payload: str, kinds: Collection[HistoryKind] | None = None
) -> list[HistoryEntry]:
    """:func:`part_history` of the part carrying QR code ``payload``."""
    part = get_part_by_payload(session, payload=payload)
    return part_history(session, part_id=part.id, kinds=kinds)
