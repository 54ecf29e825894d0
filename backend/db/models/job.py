"""The job table: one row per submitted unit of work (plan, scan, stitch, ...)."""

from __future__ import annotations

import enum
from datetime import datetime
from typing import Any

import sqlalchemy as sa
from sqlalchemy.orm import Mapped, mapped_column

from backend.core.clock import utcnow

from .base import Base, new_id


class JobState(enum.StrEnum):
    queued = "queued"
    running = "running"
    succeeded = "succeeded"
    failed = "failed"
    cancelled = "cancelled"
    interrupted = "interrupted"
    """A job that moves the robot lost its worker mid-motion: it waits for an operator to
    resume or abort it (never restarted by itself)."""

    @property
    def finished(self) -> bool:
        return self in (JobState.succeeded, JobState.failed, JobState.cancelled)


class Job(Base):
    """A job's whole lifecycle, persisted so it survives API and worker restarts.

    ``result`` holds the job function's JSON result (artifact digests and row ids);
    ``error`` a readable one-line reason when it failed.
    """

    __tablename__ = "jobs"

    id: Mapped[str] = mapped_column(sa.String(32), primary_key=True, default=new_id)
    kind: Mapped[str] = mapped_column(sa.String(64), index=True)
    params: Mapped[dict[str, Any]] = mapped_column(sa.JSON, default=dict)
    state: Mapped[JobState] = mapped_column(
        sa.Enum(JobState, name="job_state", native_enum=False, length=16),
        default=JobState.queued,
        index=True,
    )
    progress: Mapped[float] = mapped_column(sa.Float, default=0.0)
    stage: Mapped[str | None] = mapped_column(sa.String(64))
    message: Mapped[str | None] = mapped_column(sa.Text)
    attempts: Mapped[int] = mapped_column(sa.Integer, default=0)
    max_attempts: Mapped[int] = mapped_column(sa.Integer, default=1)
    timeout_s: Mapped[float | None] = mapped_column(sa.Float)
    cancel_requested: Mapped[bool] = mapped_column(sa.Boolean, default=False)
    result: Mapped[dict[str, Any] | None] = mapped_column(sa.JSON)
    error: Mapped[str | None] = mapped_column(sa.Text)
    worker_id: Mapped[str | None] = mapped_column(sa.String(128))
    created_by: Mapped[str | None] = mapped_column(sa.String(64))
    """The user who submitted it (None when auth is off)."""
    cancelled_by: Mapped[str | None] = mapped_column(sa.String(64))
    """The user who asked for its cancellation."""
    part_id: Mapped[str | None] = mapped_column(
        sa.String(32), sa.ForeignKey("parts.id", ondelete="SET NULL"), index=True
    )
    created_at: Mapped[datetime] = mapped_column(
        sa.DateTime(timezone=True), default=utcnow, index=True
    )
    started_at: Mapped[datetime | None] = mapped_column(sa.DateTime(timezone=True))
    finished_at: Mapped[datetime | None] = mapped_column(sa.DateTime(timezone=True))
    heartbeat_at: Mapped[datetime | None] = mapped_column(sa.DateTime(timezone=True))
