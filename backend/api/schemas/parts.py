"""Schemas of the parts resource."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from pydantic import BaseModel, ConfigDict, Field


class MarkerCreate(BaseModel):
    payload: str = Field(min_length=1, max_length=512, description="Decoded QR text.")
    label: str | None = Field(None, max_length=200)
    size_m: float | None = Field(None, gt=0, le=2.0, description="Printed code side [m].")


class MarkerPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: str
    payload: str
    label: str | None
    size_m: float | None
    created_at: datetime


class PartCreate(BaseModel):
    name: str = Field(min_length=1, max_length=200)
    description: str | None = None
    markers: list[MarkerCreate] = Field(default_factory=list)


class PartPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: str
    name: str
    description: str | None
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
