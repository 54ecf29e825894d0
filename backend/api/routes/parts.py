"""Parts, their QR markers and their inspection history."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from backend.api.auth import OperatorDep, recorded_name
from backend.api.deps import IdPath, OffsetQuery, SessionDep, WriteAuth
from backend.api.schemas import SafeStr
from backend.api.schemas.parts import (
    PAYLOAD_LENGTH,
    HistoryEntryPublic,
    MarkerCreate,
    MarkerPublic,
    PartCreate,
    PartHistoryPublic,
    PartPublic,
    PartsPublic,
)
from backend.api.schemas.problems import problem_responses
from backend.db import Part, crud

router = APIRouter(prefix="/parts", tags=["parts"])

PayloadQuery = Annotated[SafeStr, Query(min_length=1, max_length=PAYLOAD_LENGTH)]


def _history(session: SessionDep, part: Part) -> PartHistoryPublic:
    entries = crud.part_history(session, part_id=part.id)
    return PartHistoryPublic(
        part=PartPublic.model_validate(part),
        data=[HistoryEntryPublic.model_validate(e) for e in entries],
        count=len(entries),
    )


@router.post("", status_code=201, responses=problem_responses(409))
def create_part(body: PartCreate, session: SessionDep, who: OperatorDep) -> PartPublic:
    """Register a part with the QR markers stuck on it; a payload already taken is a 409."""
    part = crud.create_part(session, name=body.name, description=body.description)
    part.created_by = recorded_name(who)
    for m in body.markers:
        crud.add_marker(session, part_id=part.id, payload=m.payload, label=m.label, size_m=m.size_m)
    session.commit()
    session.refresh(part)
    return PartPublic.model_validate(part)


@router.get("")
def list_parts(
    session: SessionDep,
    q: Annotated[
        SafeStr | None,
        Query(max_length=PAYLOAD_LENGTH, description="Substring of the name or a QR payload."),
    ] = None,
    offset: OffsetQuery = 0,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
) -> PartsPublic:
    """Parts, newest first; ``q`` searches names and QR payloads."""
    parts, count = crud.list_parts(session, search=q, offset=offset, limit=limit)
    return PartsPublic(data=[PartPublic.model_validate(p) for p in parts], count=count)


@router.get("/by-qr", responses=problem_responses(404))
def get_part_by_qr(session: SessionDep, payload: PayloadQuery) -> PartPublic:
    """The part carrying the QR code ``payload`` (exact match)."""
    return PartPublic.model_validate(crud.get_part_by_payload(session, payload=payload))


@router.get("/by-qr/history", responses=problem_responses(404))
def get_history_by_qr(session: SessionDep, payload: PayloadQuery) -> PartHistoryPublic:
    """A part's history (sessions, captures, plans, scans, C-scans, twins) by a QR payload."""
    return _history(session, crud.get_part_by_payload(session, payload=payload))


@router.get("/{part_id}")
def get_part(part_id: IdPath, session: SessionDep) -> PartPublic:
    return PartPublic.model_validate(crud.get_part(session, part_id=part_id))


@router.get("/{part_id}/history")
def get_history(part_id: IdPath, session: SessionDep) -> PartHistoryPublic:
    """Everything recorded about the part, in time order."""
    return _history(session, crud.get_part(session, part_id=part_id))


@router.post("/{part_id}/markers", status_code=201, dependencies=[WriteAuth])
def add_marker(part_id: IdPath, body: MarkerCreate, session: SessionDep) -> MarkerPublic:
    """Stick another QR marker on the part."""
    marker = crud.add_marker(
        session, part_id=part_id, payload=body.payload, label=body.label, size_m=body.size_m
    )
    session.commit()
    return MarkerPublic.model_validate(marker)
