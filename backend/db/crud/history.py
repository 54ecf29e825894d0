"""A part's inspection history: everything recorded about it, in time order."""

from __future__ import annotations

from collections.abc import Callable, Collection
from dataclasses import dataclass, field
from datetime import datetime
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


def _session_entry(r: InspectionSession) -> HistoryEntry:
    who = f" by {r.operator}" if r.operator else ""
    return HistoryEntry(
        "session",
        r.id,
        r.started_at,
        r.id,
        f"inspection session{who}",
        {"operator": r.operator, "notes": r.notes, "finished_at": r.finished_at},
    )


def _capture_entry(r: Capture) -> HistoryEntry:
    return HistoryEntry(
        "capture",
        r.id,
        r.captured_at,
        r.session_id,
        f"RGB-D capture ({r.source.value})",
        {"rgb_digest": r.rgb_digest, "depth_digest": r.depth_digest, "station_id": r.station_id},
    )


def _plan_entry(r: Plan) -> HistoryEntry:
    return HistoryEntry(
        "plan",
        r.id,
        r.created_at,
        r.session_id,
        f"scan plan, {r.n_waypoints} waypoints",
        {
            "capture_id": r.capture_id,
            "plan_digest": r.plan_digest,
            "path_length_m": r.path_length_m,
        },
    )


def _scan_entry(r: Scan) -> HistoryEntry:
    return HistoryEntry(
        "scan",
        r.id,
        r.started_at or r.created_at,
        r.session_id,
        f"scan {r.state.value}",
        {"plan_id": r.plan_id, "state": r.state.value, "summary": r.summary},
    )


def _cscan_entry(r: CScan) -> HistoryEntry:
    return HistoryEntry(
        "cscan",
        r.id,
        r.created_at,
        r.session_id,
        f"{r.kind.value} C-scan",
        {"scan_id": r.scan_id, "kind": r.kind.value, "image_digest": r.image_digest},
    )


def _stitch_entry(r: StitchResult) -> HistoryEntry:
    return HistoryEntry(
        "stitch",
        r.id,
        r.created_at,
        r.session_id,
        "stations stitched",
        {"artifact_digest": r.artifact_digest, "summary": r.summary},
    )


def _twin_entry(r: Twin) -> HistoryEntry:
    scope = "scan" if r.scan_id else "session"
    return HistoryEntry(
        "twin",
        r.id,
        r.created_at,
        r.session_id,
        f"digital twin of the {scope}",
        {
            "scan_id": r.scan_id,
            "job_id": r.job_id,
            "ply_digest": r.ply_digest,
            "glb_digest": r.glb_digest,
            "metrics": r.metrics,
        },
    )


_SOURCES: dict[HistoryKind, tuple[type[Base], Callable[[Any], HistoryEntry]]] = {
    "session": (InspectionSession, _session_entry),
    "capture": (Capture, _capture_entry),
    "plan": (Plan, _plan_entry),
    "scan": (Scan, _scan_entry),
    "cscan": (CScan, _cscan_entry),
    "stitch": (StitchResult, _stitch_entry),
    "twin": (Twin, _twin_entry),
}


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
        model, to_entry = _SOURCES[kind]
        column = model.__table__.c.part_id
        entries.extend(
            to_entry(r) for r in session.scalars(sa.select(model).where(column == part_id))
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
