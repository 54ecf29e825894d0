"""Raster plans computed on a capture's point cloud."""

from __future__ import annotations

from datetime import datetime
from typing import Any

import sqlalchemy as sa
from sqlalchemy.orm import Mapped, mapped_column

from backend.core.clock import utcnow

from .artifact import digest_fk
from .base import DIGEST_LENGTH, Base, new_id


class Plan(Base):
    """A scan plan: waypoints, IK branches and the chosen start configuration.

    The full plan lives in the artifact ``plan_digest``; the row keeps the parameters and a
    few summary numbers for listings. ``session_id`` and ``part_id`` are copied from the
    capture so a part's history is one indexed query.

    Attributes:
        params: The planning request (ROI, spacing [m], speed [m/s] ...), JSON.
        n_waypoints: Number of raster waypoints.
        n_lines: Number of raster lines.
        path_length_m: Length of the contact path in [m].
        reachable_fraction: Fraction of waypoints with a collision-free IK solution, in [0, 1].
        estimated_duration_s: Expected scan time at the planned speed in [s].
        summary: Any further summary values, JSON.
    """

    __tablename__ = "plans"

    id: Mapped[str] = mapped_column(sa.String(32), primary_key=True, default=new_id)
    capture_id: Mapped[str] = mapped_column(
        sa.String(32), sa.ForeignKey("captures.id", ondelete="CASCADE"), index=True
    )
    session_id: Mapped[str | None] = mapped_column(
        sa.String(32), sa.ForeignKey("inspection_sessions.id", ondelete="CASCADE"), index=True
    )
    part_id: Mapped[str | None] = mapped_column(
        sa.String(32), sa.ForeignKey("parts.id", ondelete="CASCADE"), index=True
    )
    job_id: Mapped[str | None] = mapped_column(
        sa.String(32), sa.ForeignKey("jobs.id", ondelete="SET NULL"), index=True
    )
    params: Mapped[dict[str, Any]] = mapped_column(sa.JSON, default=dict)
    plan_digest: Mapped[str] = mapped_column(sa.String(DIGEST_LENGTH), digest_fk(), index=True)
    n_waypoints: Mapped[int] = mapped_column(sa.Integer, default=0)
    n_lines: Mapped[int | None] = mapped_column(sa.Integer)
    path_length_m: Mapped[float | None] = mapped_column(sa.Float)
    reachable_fraction: Mapped[float | None] = mapped_column(sa.Float)
    estimated_duration_s: Mapped[float | None] = mapped_column(sa.Float)
    summary: Mapped[dict[str, Any]] = mapped_column(sa.JSON, default=dict)
    created_at: Mapped[datetime] = mapped_column(default=utcnow, index=True)
