"""Results of stitching a session's stations into one world frame."""

from __future__ import annotations

from datetime import datetime
from typing import Any

import sqlalchemy as sa
from sqlalchemy.orm import Mapped, mapped_column

from backend.core.clock import utcnow

from .artifact import digest_fk
from .base import DIGEST_LENGTH, Base, new_id


class StitchResult(Base):
    """One run of QR-marker stitching over a session (SPEC §5.10).

    Attributes:
        artifact_digest: The full result (links, per-link covariances, chosen central frame,
            every T_world_base), an artifact.
        summary: Small values for listings (number of links, central station, residuals [m]
            and [rad], method).
    """

    __tablename__ = "stitch_results"

    id: Mapped[str] = mapped_column(sa.String(32), primary_key=True, default=new_id)
    session_id: Mapped[str] = mapped_column(
        sa.String(32), sa.ForeignKey("inspection_sessions.id", ondelete="CASCADE"), index=True
    )
    part_id: Mapped[str | None] = mapped_column(
        sa.String(32), sa.ForeignKey("parts.id", ondelete="CASCADE"), index=True
    )
    job_id: Mapped[str | None] = mapped_column(
        sa.String(32), sa.ForeignKey("jobs.id", ondelete="SET NULL"), index=True
    )
    artifact_digest: Mapped[str] = mapped_column(sa.String(DIGEST_LENGTH), digest_fk(), index=True)
    summary: Mapped[dict[str, Any]] = mapped_column(sa.JSON, default=dict)
    created_at: Mapped[datetime] = mapped_column(default=utcnow, index=True)
