"""Inspection sessions, their stations, and what was captured and stitched in them."""

from __future__ import annotations

from typing import Annotated

import sqlalchemy as sa
from fastapi import APIRouter, Body, Query

from backend.api.auth import OperatorDep, recorded_name
from backend.api.deps import IdPath, IdQuery, OffsetQuery, SessionDep, WriteAuth
from backend.api.schemas.captures import CapturePublic, CapturesPublic
from backend.api.schemas.sessions import (
    SessionCreate,
    SessionDetailPublic,
    SessionPublic,
    SessionsPublic,
    StationCreate,
    StationPublic,
    StationsPublic,
    StitchResultPublic,
)
from backend.core.errors import ConflictError, NotFoundError
from backend.db import crud

# Three resources (sessions, stations, stitch results) on one router: stations and stitch
# results are reached by their own id too, so the paths carry their full prefixes.
router = APIRouter(tags=["sessions"])

LimitQuery = Annotated[int, Query(ge=1, le=1000)]


@router.post("/sessions", status_code=201)
def create_session(
    session: SessionDep, who: OperatorDep, body: Annotated[SessionCreate | None, Body()] = None
) -> SessionPublic:
    """Start an inspection session, of a known part or of one still to be identified."""
    body = body or SessionCreate()
    row = crud.create_session(
        session, part_id=body.part_id, operator=body.operator, notes=body.notes
    )
    row.created_by = recorded_name(who)
    session.commit()
    return SessionPublic.model_validate(row)


@router.get("/sessions")
def list_sessions(
    session: SessionDep,
    part_id: IdQuery = None,
    offset: OffsetQuery = 0,
    limit: LimitQuery = 100,
) -> SessionsPublic:
    """Sessions, newest first, optionally of one part."""
    rows, count = crud.list_sessions(session, part_id=part_id, offset=offset, limit=limit)
    return SessionsPublic(data=[SessionPublic.model_validate(r) for r in rows], count=count)


@router.get("/sessions/{session_id}")
def get_session(session_id: IdPath, session: SessionDep) -> SessionDetailPublic:
    """One session with its stations in index order."""
    return SessionDetailPublic.model_validate(crud.get_session(session, session_id=session_id))


@router.post("/sessions/{session_id}/finish", dependencies=[WriteAuth])
def finish_session(session_id: IdPath, session: SessionDep) -> SessionPublic:
    """Mark the session finished now; a 409 if it already is."""
    row = crud.finish_session(session, session_id=session_id)
    session.commit()
    return SessionPublic.model_validate(row)


@router.post("/sessions/{session_id}/stations", status_code=201, dependencies=[WriteAuth])
def create_station(
    session_id: IdPath,
    session: SessionDep,
    body: Annotated[StationCreate | None, Body()] = None,
) -> StationPublic:
    """Add a robot base station; its index defaults to one past the highest so far."""
    body = body or StationCreate()
    try:
        row = crud.create_station(
            session,
            session_id=session_id,
            index=body.index,
            scene=body.scene,
            sim_station=body.sim_station,
        )
        session.commit()
    except sa.exc.IntegrityError:
        # crud checks the index first; only a concurrent request can take it in between,
        # and the unique (session_id, index) constraint then refuses the insert.
        session.rollback()
        which = "the next index" if body.index is None else f"index {body.index}"
        raise ConflictError(
            f"session {session_id} got a station with {which} from a concurrent request; "
            "retry (without an index to take the next free one)",
            field="index",
        ) from None
    return StationPublic.model_validate(row)


@router.get("/sessions/{session_id}/stations")
def list_stations(session_id: IdPath, session: SessionDep) -> StationsPublic:
    """The session's stations in index order."""
    rows = crud.list_stations(session, session_id=session_id)
    return StationsPublic(data=[StationPublic.model_validate(r) for r in rows], count=len(rows))


@router.get("/stations/{station_id}")
def get_station(station_id: IdPath, session: SessionDep) -> StationPublic:
    return StationPublic.model_validate(crud.get_station(session, station_id=station_id))


@router.get("/sessions/{session_id}/captures")
def list_session_captures(
    session_id: IdPath,
    session: SessionDep,
    station_id: IdQuery = None,
    offset: OffsetQuery = 0,
    limit: LimitQuery = 100,
) -> CapturesPublic:
    """The session's captures, newest first, optionally of one of its stations."""
    crud.get_session(session, session_id=session_id)  # 404 for an unknown session, not []
    rows, count = crud.list_captures(
        session, session_id=session_id, station_id=station_id, offset=offset, limit=limit
    )
    return CapturesPublic(data=[CapturePublic.model_validate(r) for r in rows], count=count)


@router.get("/sessions/{session_id}/stitch")
def get_latest_stitch(session_id: IdPath, session: SessionDep) -> StitchResultPublic:
    """The session's newest stitch result; a 404 until the session has been stitched."""
    crud.get_session(session, session_id=session_id)
    row = crud.latest_stitch_result(session, session_id=session_id)
    if row is None:
        raise NotFoundError(f"session {session_id} has not been stitched yet", field="session_id")
    return StitchResultPublic.model_validate(row)


@router.get("/stitch-results/{stitch_id}")
def get_stitch_result(stitch_id: IdPath, session: SessionDep) -> StitchResultPublic:
    return StitchResultPublic.model_validate(crud.get_stitch_result(session, stitch_id=stitch_id))
