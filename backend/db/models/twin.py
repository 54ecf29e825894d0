"""Digital twins: reconstructed meshes carrying NDT layers."""

from __future__ import annotations

from datetime import datetime
from typing import Any

import sqlalchemy as sa
from sqlalchemy.orm import Mapped, mapped_column

from backend.core.clock import utcnow

from .artifact import digest_fk
from .base import DIGEST_LENGTH, Base, new_id


class Twin(Base):
    """A reconstructed surface of one scan, or of a whole stitched session (SPEC §5.8).

    At least one of ``scan_id`` and ``session_id`` is set.

    Attributes:
        ply_digest: The mesh with per-vertex NDT attributes (PLY), an artifact.
        glb_digest: The same mesh for the browser (GLB), an artifact.
        metrics: Reconstruction metrics (vertex/face counts, coverage fraction, error against
            ground truth in [m] in simulation ...), JSON.
    """

    __tablename__ = "twins"
    __table_args__ = (
        sa.CheckConstraint("scan_id IS NOT NULL OR session_id IS NOT NULL", name="scan_or_session"),
    )

    id: Mapped[str] = mapped_column(sa.String(32), primary_key=True, default=new_id)
    scan_id: Mapped[str | None] = mapped_column(
        sa.String(32), sa.ForeignKey("scans.id", ondelete="CASCADE"), index=True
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
    ply_digest: Mapped[str | None] = mapped_column(
        sa.String(DIGEST_LENGTH), digest_fk(), index=True
    )
    glb_digest: Mapped[str | None] = mapped_column(
        sa.String(DIGEST_LENGTH), digest_fk(), index=True
    )
    metrics: Mapped[dict[str, Any]] = mapped_column(sa.JSON, default=dict)
    created_at: Mapped[datetime] = mapped_column(default=utcnow, index=True)
