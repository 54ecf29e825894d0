"""Schemas of the captures resource."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, FiniteFloat

from .constraints import MAX_INT64, IdStr, SafeStr, column_length


class MarkerDetectionPublic(BaseModel):
    """A QR code read from the capture's colour image."""

    payload: str
    corners_px: list[list[float]] = Field(
        description="(u, v) [px] of the module grid's top-left, top-right, bottom-right and "
        "bottom-left corners."
    )
    decoder: str = Field(description='"opencv" or "zxing".')
    refined: bool = Field(description="Corners fitted to the image's edges (sub-pixel).")


class CapturePublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: str
    source: str
    scene: str | None
    part_id: str | None
    session_id: str | None
    station_id: str | None
    created_by: str | None = Field(
        None, description="The user who made it (null when auth is off)."
    )
    rgb_digest: str
    depth_digest: str | None
    depth_scale_m: float | None
    intrinsics: dict[str, Any]
    T_base_camera: list[Any] | None
    T_base_flange: list[Any] | None
    joint_positions: list[float] | None
    markers: list[MarkerDetectionPublic] = Field(
        default_factory=list,
        description="QR codes read from the colour image; a capture uploaded without a part "
        "is attached to the one registered part whose code it shows.",
    )
    captured_at: datetime


class CapturesPublic(BaseModel):
    data: list[CapturePublic]
    count: int


class SimulatedCaptureCreate(BaseModel):
    """Ask the simulated cell for a capture (runs as a ``sim.capture`` job)."""

    scene: SafeStr = Field(
        min_length=1,
        max_length=column_length("captures", "scene"),
        description="A built-in scene's name (GET /api/v1/sim/scenes lists them); never a "
        "file path.",
    )
    station: int = Field(0, ge=0, le=2**31 - 1)
    look_at: list[FiniteFloat] | None = Field(
        None, min_length=3, max_length=3, description="Target in the station's base frame [m]."
    )
    distance: float | None = Field(None, gt=0.25, le=3.0, description="Stand-off [m].")
    seed: int = Field(0, ge=0, le=MAX_INT64)
    part_id: IdStr | None = None
    session_id: IdStr | None = None


class ArtifactPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    digest: str
    size_bytes: int
    media_type: str
    original_name: str | None
