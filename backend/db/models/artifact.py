"""The artifacts table: one row per content-addressed file in the artifact store."""

from __future__ import annotations

from datetime import datetime

import sqlalchemy as sa
from sqlalchemy.orm import Mapped, mapped_column

from backend.core.clock import utcnow

from .base import DIGEST_LENGTH, Base


class Artifact(Base):
    """A blob in the artifact store, named by the sha256 of its bytes.

    Rows elsewhere reference an artifact by ``digest`` (a foreign key here), so a row never
    points at bytes the store does not know. The bytes live at ``root/ab/cd/<digest>``
    (see :class:`backend.storage.ArtifactStore`).
    """

    __tablename__ = "artifacts"

    digest: Mapped[str] = mapped_column(sa.String(DIGEST_LENGTH), primary_key=True)
    size_bytes: Mapped[int] = mapped_column(sa.BigInteger)
    media_type: Mapped[str] = mapped_column(sa.String(128), default="application/octet-stream")
    original_name: Mapped[str | None] = mapped_column(sa.String(255))
    created_at: Mapped[datetime] = mapped_column(default=utcnow, index=True)


def digest_fk() -> sa.ForeignKey:
    """Foreign key to ``artifacts.digest``; an artifact still referenced cannot be deleted."""
    return sa.ForeignKey("artifacts.digest", ondelete="RESTRICT")
