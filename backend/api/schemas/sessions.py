"""Schemas of the inspection sessions, their stations and their stitch results."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from .constraints import MAX_TEXT_LENGTH, IdStr, SafeStr, column_length

MAX_STATION_INDEX = 2**31 - 1
"""Largest station index: what the ``stations.index`` INTEGER column holds."""


class SessionCreate(BaseModel):
    """Body of ``POST /api/v1/sessions``; every field may be left out."""

    part_id: IdStr | None = Field(
        None, description="The part inspected; may be set later, e.g. once its QR code is read."
    )
    operator: SafeStr | None = Field(
        None, max_length=column_length("inspection_sessions", "operator")
    )
    notes: SafeStr | None = Field(None, max_length=MAX_TEXT_LENGTH)


class StationCreate(BaseModel):
    """Body of ``POST /api/v1/sessions/{id}/stations``; every field may be left out."""

    index: int | None = Field(
        None,
        ge=0,
        le=MAX_STATION_INDEX,
        description="0-based position in the session; default one past the highest so far.",
    )
    scene: SafeStr | None = Field(
        None,
        min_length=1,
        max_length=column_length("stations", "scene"),
        description="Simulator scene of the station (none on real hardware).",
    )
    sim_station: SafeStr | None = Field(
        None,
        min_length=1,
        max_length=column_length("stations", "sim_station"),
        description="The scene's name for this base placement.",
    )


class StationPublic(BaseModel):
    """A robot base position within a session. Times are UTC."""

    model_config = ConfigDict(from_attributes=True)

    id: str
    session_id: str
    index: int
    T_world_base: list[list[float]] | None = Field(
        description="Pose of the station's robot base in the session's world frame, a 4×4 "
        "homogeneous matrix [m]; null until the session is stitched."
    )
    scene: str | None
    sim_station: str | None
    created_at: datetime


class StationsPublic(BaseModel):
    data: list[StationPublic]
    count: int


class SessionPublic(BaseModel):
    """An inspection session: one visit to a part. Times are UTC."""

    model_config = ConfigDict(from_attributes=True)

    id: str
    part_id: str | None
    operator: str | None
    created_by: str | None = Field(
        None, description="The user who made it (null when auth is off)."
    )
    notes: str | None
    started_at: datetime
    finished_at: datetime | None = Field(description="Null while the session is open.")
    created_at: datetime


class SessionDetailPublic(SessionPublic):
    """A session with its stations in index order."""

    stations: list[StationPublic]


class SessionsPublic(BaseModel):
    data: list[SessionPublic]
    count: int


class StitchResultPublic(BaseModel):
    """One run of QR-marker stitching over a session; the station poses it found are the
    stations' ``T_world_base``."""

    model_config = ConfigDict(from_attributes=True)

    id: str
    session_id: str
    part_id: str | None
    job_id: str | None = Field(description="The job that stitched, if a job did.")
    artifact_digest: str = Field(description="The full result (stitch.json), an artifact.")
    summary: dict[str, Any] = Field(
        description="Small values for listings: links, reference station, residuals, method."
    )
    created_at: datetime
