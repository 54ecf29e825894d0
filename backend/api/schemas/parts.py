"""Schemas of the parts resource."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from .constraints import MAX_TEXT_LENGTH, SafeStr, column_length

PAYLOAD_LENGTH = column_length("qr_markers", "payload")
"""Longest QR payload [characters]: its column's."""
MAX_MARKERS = 100
"""Most markers registered with one part in one request."""


class MarkerCreate(BaseModel):
    payload: SafeStr = Field(
        min_length=1, max_length=PAYLOAD_LENGTH, description="Decoded QR text."
    )
    label: SafeStr | None = Field(None, max_length=column_length("qr_markers", "label"))
    size_m: float | None = Field(None, gt=0, le=2.0, description="Printed code side [m].")


class MarkerPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: str
    payload: str
    label: str | None
    size_m: float | None
    created_at: datetime


class PartCreate(BaseModel):
    name: SafeStr = Field(min_length=1, max_length=column_length("parts", "name"))
    description: SafeStr | None = Field(None, max_length=MAX_TEXT_LENGTH)
    markers: list[MarkerCreate] = Field(default_factory=list, max_length=MAX_MARKERS)


class PartPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: str
    name: str
    description: str | None
    created_by: str | None = Field(
        None, description="The user who made it (null when auth is off)."
    )
    created_at: datetime
    markers: list[MarkerPublic]


class PartsPublic(BaseModel):
    data: list[PartPublic]
    count: int


class HistoryEntryPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    kind: str
    id: str
    at: datetime
    session_id: str | None
    title: str
    detail: dict[str, Any]


class PartHistoryPublic(BaseModel):
    part: PartPublic
    data: list[HistoryEntryPublic]
    count: int
