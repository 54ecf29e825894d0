"""Inspection sessions and the robot base stations within them."""

from __future__ import annotations

from datetime import datetime
from typing import TYPE_CHECKING, Any

import sqlalchemy as sa
from sqlalchemy.orm import Mapped, mapped_column, relationship

from backend.core.clock import utcnow

from .base import Base, new_id

if TYPE_CHECKING:
    from .part import Part


class InspectionSession(Base):
    """One visit to a part: an operator, a set of stations, and everything captured there.

    ``part_id`` may stay empty until a QR code identifies the part.
    """

    __tablename__ = "inspection_sessions"

    id: Mapped[str] = mapped_column(sa.String(32), primary_key=True, default=new_id)
    part_id: Mapped[str | None] = mapped_column(
        sa.String(32), sa.ForeignKey("parts.id", ondelete="CASCADE"), index=True
    )
    operator: Mapped[str | None] = mapped_column(sa.String(128))
    created_by: Mapped[str | None] = mapped_column(sa.String(64))
    """The user who made it (None when auth is off)."""
    notes: Mapped[str | None] = mapped_column(sa.Text)
    started_at: Mapped[datetime] = mapped_column(default=utcnow, index=True)
    finished_at: Mapped[datetime | None] = mapped_column()
    created_at: Mapped[datetime] = mapped_column(default=utcnow)

    part: Mapped[Part | None] = relationship(back_populates="sessions")
    stations: Mapped[list[Station]] = relationship(
        back_populates="session",
        cascade="all, delete-orphan",
        passive_deletes=True,
        order_by="Station.index",
    )


class Station(Base):
    """A robot base position within a session.

    Attributes:
        index: 0-based order of the station within its session (unique per session).
        T_world_base: Pose of this station's robot base in the session's world frame as a
            4×4 homogeneous matrix (nested lists, metres); ``None`` until stitched.
        scene: Simulator scene the station belongs to (``None`` on real hardware).
        sim_station: The simulator's name of the base placement in that scene.
    """

    __tablename__ = "stations"
    __table_args__ = (sa.UniqueConstraint("session_id", "index"),)

    id: Mapped[str] = mapped_column(sa.String(32), primary_key=True, default=new_id)
    session_id: Mapped[str] = mapped_column(
        sa.String(32), sa.ForeignKey("inspection_sessions.id", ondelete="CASCADE"), index=True
    )
    index: Mapped[int] = mapped_column(sa.Integer)
    T_world_base: Mapped[list[Any] | None] = mapped_column("t_world_base", sa.JSON)
    scene: Mapped[str | None] = mapped_column(sa.String(128))
    sim_station: Mapped[str | None] = mapped_column(sa.String(128))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)

    session: Mapped[InspectionSession] = relationship(back_populates="stations")
