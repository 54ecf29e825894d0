"""Inspection sessions and their stations."""

from __future__ import annotations

from datetime import datetime

import sqlalchemy as sa
from numpy.typing import ArrayLike
from sqlalchemy.orm import Session

from backend.core.clock import utcnow

from ..errors import InvalidRecordError, RecordConflictError
from ..models import (
    Capture,
    CScan,
    InspectionSession,
    Part,
    Plan,
    Scan,
    Station,
    StitchResult,
    Twin,
)
from ._common import get_or_raise, insert, page, pose_json, where_given


def create_session(
    session: Session,
    *,
    part_id: str | None = None,
    operator: str | None = None,
    notes: str | None = None,
    started_at: datetime | None = None,
) -> InspectionSession:
    """Start an inspection session, for a known part or one still to be identified.

    Raises:
        RecordNotFoundError: ``part_id`` names no part.
    """
    if part_id is not None:
        get_or_raise(session, Part, part_id, what="part")
    row = InspectionSession(part_id=part_id, operator=operator, notes=notes)
    return insert(session, row, started_at=started_at)


def get_session(session: Session, *, session_id: str) -> InspectionSession:
    """The inspection session ``session_id``; raises ``RecordNotFoundError``."""
    return get_or_raise(session, InspectionSession, session_id, what="session")


def list_sessions(
    session: Session, *, part_id: str | None = None, offset: int = 0, limit: int = 100
) -> tuple[list[InspectionSession], int]:
    """Sessions, newest first, optionally of one part; returns ``(items, count)``."""
    stmt = where_given(sa.select(InspectionSession), (InspectionSession.part_id, part_id))
    stmt = stmt.order_by(InspectionSession.started_at.desc(), InspectionSession.id)
    return page(session, stmt, offset=offset, limit=limit)


def finish_session(
    session: Session, *, session_id: str, finished_at: datetime | None = None
) -> InspectionSession:
    """Mark a session finished (now, unless ``finished_at`` is given).

    Raises:
        RecordConflictError: It is already finished.
        InvalidRecordError: ``finished_at`` is before the start.
    """
    row = get_session(session, session_id=session_id)
    if row.finished_at is not None:
        raise RecordConflictError(
            f"session {session_id} already finished at {row.finished_at.isoformat()}"
        )
    end = finished_at or utcnow()
    if end < row.started_at:
        raise InvalidRecordError(
            f"finished_at {end.isoformat()} is before started_at {row.started_at.isoformat()}",
            field="finished_at",
        )
    row.finished_at = end
    session.flush()
    return row


_PART_DENORMALISED = (Capture, Plan, Scan, CScan, StitchResult, Twin)


def identify_session_part(session: Session, *, session_id: str, part_id: str) -> InspectionSession:
    """Attach the part (identified late, e.g. by its QR code) to a session and its results.

    Every capture, plan, scan, C-scan, stitch result and twin of the session that had no
    part gets ``part_id`` too, so they appear in the part's history.

    Raises:
        RecordConflictError: The session already belongs to a different part.
    """
    row = get_session(session, session_id=session_id)
    get_or_raise(session, Part, part_id, what="part")
    if row.part_id is not None and row.part_id != part_id:
        raise RecordConflictError(
            f"session {session_id} already belongs to part {row.part_id}", field="part_id"
        )
    row.part_id = part_id
    for model in _PART_DENORMALISED:
        session.execute(
            sa.update(model)
            .where(model.session_id == session_id, model.part_id.is_(None))
            .values(part_id=part_id)
            .execution_options(synchronize_session="fetch")
        )
    session.flush()
    return row


def create_station(
    session: Session,
    *,
    session_id: str,
    index: int | None = None,
    T_world_base: ArrayLike | None = None,
    scene: str | None = None,
    sim_station: str | None = None,
) -> Station:
    """Add a robot base station to a session.

    Args:
        index: Position in the session; default one past the highest so far (0 first).
        T_world_base: Pose of the base in the world frame, (4, 4) [m]; usually set later by
            stitching (:func:`set_station_pose`).
        scene: Simulator scene name; ``sim_station`` the scene's name for this placement.

    Raises:
        RecordConflictError: The session already has a station with this index.
    """
    get_session(session, session_id=session_id)
    if index is None:
        highest = session.scalar(
            sa.select(sa.func.max(Station.index)).where(Station.session_id == session_id)
        )
        index = 0 if highest is None else int(highest) + 1
    elif index < 0:
        raise InvalidRecordError(f"station index must be >= 0, got {index}", field="index")
    clash = session.scalar(
        sa.select(Station.id).where(Station.session_id == session_id, Station.index == index)
    )
    if clash is not None:
        raise RecordConflictError(
            f"session {session_id} already has station {index} ({clash})", field="index"
        )
    row = Station(
        session_id=session_id,
        index=index,
        T_world_base=pose_json(T_world_base, field="T_world_base"),
        scene=scene,
        sim_station=sim_station,
    )
    return insert(session, row)


def get_station(session: Session, *, station_id: str) -> Station:
    """The station ``station_id``; raises ``RecordNotFoundError``."""
    return get_or_raise(session, Station, station_id, what="station")


def list_stations(session: Session, *, session_id: str) -> list[Station]:
    """A session's stations in index order."""
    get_session(session, session_id=session_id)
    return list(
        session.scalars(
            sa.select(Station).where(Station.session_id == session_id).order_by(Station.index)
        )
    )


def set_station_pose(
    session: Session, *, station_id: str, T_world_base: ArrayLike | None
) -> Station:
    """Set (or clear, with ``None``) a station's stitched pose T_world_base, (4, 4) [m]."""
    row = get_station(session, station_id=station_id)
    row.T_world_base = pose_json(T_world_base, field="T_world_base")
    session.flush()
    return row
