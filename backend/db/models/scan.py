"""Executed scans and the C-scan images derived from them."""

from __future__ import annotations

import enum
from datetime import datetime
from typing import TYPE_CHECKING, Any

import sqlalchemy as sa
from sqlalchemy.orm import Mapped, mapped_column, relationship

from backend.core.clock import utcnow

from .artifact import digest_fk
from .base import DIGEST_LENGTH, Base, new_id

if TYPE_CHECKING:
    from .cscan import CScan


class ScanState(enum.StrEnum):
    pending = "pending"
    running = "running"
    completed = "completed"
    aborted = "aborted"
    """Stopped protectively (force limit, contact lost, joint limit) or cancelled."""
    failed = "failed"

    @property
    def finished(self) -> bool:
        return self in (ScanState.completed, ScanState.aborted, ScanState.failed)


class Scan(Base):
    """One contact sweep (a plan executed, or a CSFA discovery run with no plan).

    Attributes:
        telemetry_digest: Recorded poses, wrenches, laser points and A-scans/taps (artifact).
        summary_digest: The scan's summary document (artifact), when written.
        summary: Small summary values for listings (duration [s], contact fraction,
            probe-offset std [m], stop reason ...).
    """

    __tablename__ = "scans"

    id: Mapped[str] = mapped_column(sa.String(32), primary_key=True, default=new_id)
    plan_id: Mapped[str | None] = mapped_column(
        sa.String(32), sa.ForeignKey("plans.id", ondelete="CASCADE"), index=True
    )
    station_id: Mapped[str | None] = mapped_column(
        sa.String(32), sa.ForeignKey("stations.id", ondelete="SET NULL"), index=True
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
    state: Mapped[ScanState] = mapped_column(
        sa.Enum(ScanState, name="scan_state", native_enum=False, length=16),
        default=ScanState.pending,
        index=True,
    )
    telemetry_digest: Mapped[str | None] = mapped_column(
        sa.String(DIGEST_LENGTH), digest_fk(), index=True
    )
    summary_digest: Mapped[str | None] = mapped_column(
        sa.String(DIGEST_LENGTH), digest_fk(), index=True
    )
    summary: Mapped[dict[str, Any]] = mapped_column(sa.JSON, default=dict)
    started_at: Mapped[datetime | None] = mapped_column()
    finished_at: Mapped[datetime | None] = mapped_column()
    created_at: Mapped[datetime] = mapped_column(default=utcnow, index=True)

    cscans: Mapped[list[CScan]] = relationship(
        back_populates="scan",
        cascade="all, delete-orphan",
        passive_deletes=True,
        order_by="CScan.created_at",
    )
