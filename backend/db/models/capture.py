"""RGB-D captures: the images, intrinsics and robot poses of one camera shot."""

from __future__ import annotations

import enum
from datetime import datetime
from typing import Any

import sqlalchemy as sa
from sqlalchemy.orm import Mapped, mapped_column

from backend.core.clock import utcnow

from .artifact import digest_fk
from .base import DIGEST_LENGTH, Base, new_id


class CaptureSource(enum.StrEnum):
    upload = "upload"
    simulator = "simulator"


class Capture(Base):
    """One RGB-D shot, taken by the (simulated) camera or uploaded.

    Attributes:
        rgb_digest: The colour image (PNG), an artifact digest.
        depth_digest: The 16-bit depth PNG; values times ``depth_scale_m`` are metres.
        depth_scale_m: Metres per depth unit (RealSense: 1e-4).
        intrinsics: ``{"width", "height", "fx", "fy", "cx", "cy"}`` in pixels, plus an optional
            ``"distortion"`` list (OpenCV order).
        T_base_camera: Optical camera frame in the robot base frame, 4×4 nested lists [m].
        T_base_flange: Flange in the robot base frame at capture time, 4×4 nested lists [m].
        joint_positions: Robot joint angles at capture time in [rad], shape (6,).
        scene: The simulator scene name when ``source == "simulator"``.
        markers: The QR codes read from the colour image, each ``{"payload",
            "corners_px": [[u, v] × 4] (TL, TR, BR, BL of the module grid), "decoder",
            "refined"}`` (``backend.perception.decode_markers``).
    """

    __tablename__ = "captures"

    id: Mapped[str] = mapped_column(sa.String(32), primary_key=True, default=new_id)
    session_id: Mapped[str | None] = mapped_column(
        sa.String(32), sa.ForeignKey("inspection_sessions.id", ondelete="CASCADE"), index=True
    )
    station_id: Mapped[str | None] = mapped_column(
        sa.String(32), sa.ForeignKey("stations.id", ondelete="SET NULL"), index=True
    )
    part_id: Mapped[str | None] = mapped_column(
        sa.String(32), sa.ForeignKey("parts.id", ondelete="CASCADE"), index=True
    )
    rgb_digest: Mapped[str] = mapped_column(sa.String(DIGEST_LENGTH), digest_fk(), index=True)
    depth_digest: Mapped[str | None] = mapped_column(
        sa.String(DIGEST_LENGTH), digest_fk(), index=True
    )
    depth_scale_m: Mapped[float | None] = mapped_column(sa.Float)
    intrinsics: Mapped[dict[str, Any]] = mapped_column(sa.JSON)
    T_base_camera: Mapped[list[Any] | None] = mapped_column("t_base_camera", sa.JSON)
    created_by: Mapped[str | None] = mapped_column(sa.String(64))
    """The user who made it (None when auth is off)."""
    T_base_flange: Mapped[list[Any] | None] = mapped_column("t_base_flange", sa.JSON)
    joint_positions: Mapped[list[float] | None] = mapped_column(sa.JSON)
    source: Mapped[CaptureSource] = mapped_column(
        sa.Enum(CaptureSource, name="capture_source", native_enum=False, length=16)
    )
    scene: Mapped[str | None] = mapped_column(sa.String(128))
    markers: Mapped[list[dict[str, Any]]] = mapped_column(
        sa.JSON, default=list, server_default=sa.text("'[]'")
    )
    captured_at: Mapped[datetime] = mapped_column(default=utcnow, index=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
