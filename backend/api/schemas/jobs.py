"""Schemas of the jobs resource: ``JobCreate``, ``JobPublic``, ``JobsPublic``, kinds."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, field_validator

from backend.db import JobState

from .constraints import (
    MAX_PARAMS_BYTES,
    MAX_PARAMS_DEPTH,
    IdStr,
    JsonParams,
    SafeStr,
    column_length,
)

MAX_TIMEOUT_S = 7 * 24 * 3600.0
"""Longest wall-clock limit a job may ask for, in [s] (a week)."""


class JobCreate(BaseModel):
    """Body of ``POST /api/v1/jobs``."""

    model_config = ConfigDict(extra="forbid")

    kind: SafeStr = Field(
        ..., min_length=1, max_length=column_length("jobs", "kind"), examples=["selftest.sleep"]
    )
    params: JsonParams = Field(
        default_factory=dict,
        examples=[{"seconds": 2, "steps": 10}],
        description=f"The kind's params: finite numbers only, at most {MAX_PARAMS_BYTES} bytes "
        f"as JSON, nested at most {MAX_PARAMS_DEPTH} deep.",
    )
    part_id: IdStr | None = None
    timeout_s: float | None = Field(
        None, gt=0, le=MAX_TIMEOUT_S, allow_inf_nan=False, description="Wall-clock limit in [s]."
    )


class JobPublic(BaseModel):
    """A job as clients see it. Times are UTC."""

    model_config = ConfigDict(from_attributes=True)

    id: str
    kind: str
    params: dict[str, Any]
    state: JobState
    progress: float = Field(description="Fraction done in [0, 1].")
    stage: str | None
    message: str | None
    attempts: int
    max_attempts: int
    timeout_s: float | None
    cancel_requested: bool
    result: dict[str, Any] | None
    error: str | None
    worker_id: str | None
    part_id: str | None
    created_by: str | None = Field(
        None, description="The user who submitted it (null when auth is off)."
    )
    cancelled_by: str | None = Field(None, description="The user who asked to cancel it.")
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    heartbeat_at: datetime | None

    @field_validator("created_at", "started_at", "finished_at", "heartbeat_at")
    @classmethod
    def _utc(cls, value: datetime | None) -> datetime | None:
        # SQLite returns naive datetimes; every stored time is UTC.
        if value is not None and value.tzinfo is None:
            return value.replace(tzinfo=UTC)
        return value


class JobsPublic(BaseModel):
    """A page of jobs and the number of all matches."""

    data: list[JobPublic]
    count: int


class JobKindPublic(BaseModel):
    """A registered job kind and the JSON schema of its params."""

    name: str
    description: str
    params_schema: dict[str, Any]


class JobKindsPublic(BaseModel):
    data: list[JobKindPublic]
    count: int
