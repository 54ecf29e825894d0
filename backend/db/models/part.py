"""Parts and the QR markers stuck on them."""

from __future__ import annotations

from datetime import datetime
from typing import TYPE_CHECKING

import sqlalchemy as sa
from sqlalchemy.orm import Mapped, mapped_column, relationship

from backend.core.clock import utcnow

from .base import Base, new_id

if TYPE_CHECKING:
    from .inspection import InspectionSession


class Part(Base):
    """A physical part under inspection (a lifeboat hull, a moulded panel ...).

    A part is identified in the field by any of its QR markers' payloads.
    """

    __tablename__ = "parts"

    id: Mapped[str] = mapped_column(sa.String(32), primary_key=True, default=new_id)
    name: Mapped[str] = mapped_column(sa.String(200), index=True)
    description: Mapped[str | None] = mapped_column(sa.Text)
    created_by: Mapped[str | None] = mapped_column(sa.String(64))
    """The user who made it (None when auth is off)."""
    created_at: Mapped[datetime] = mapped_column(default=utcnow, index=True)

    markers: Mapped[list[QrMarker]] = relationship(
        back_populates="part",
        cascade="all, delete-orphan",
        passive_deletes=True,
        order_by="QrMarker.created_at",
    )
    sessions: Mapped[list[InspectionSession]] = relationship(
        back_populates="part", passive_deletes=True, order_by="InspectionSession.started_at"
    )


class QrMarker(Base):
    """A QR code stuck on a part; its payload is unique across all parts.

    Attributes:
        payload: The decoded text of the code.
        size_m: Side length of the printed code in [m], when known (needed by the PnP
            baseline of SPEC §5.10; the SIFT method does not need it).
        label: Human-facing name of the marker ("port bow").
    """

    __tablename__ = "qr_markers"

    id: Mapped[str] = mapped_column(sa.String(32), primary_key=True, default=new_id)
    part_id: Mapped[str] = mapped_column(
        sa.String(32), sa.ForeignKey("parts.id", ondelete="CASCADE"), index=True
    )
    payload: Mapped[str] = mapped_column(sa.String(512), unique=True)
    label: Mapped[str | None] = mapped_column(sa.String(200))
    size_m: Mapped[float | None] = mapped_column(sa.Float)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)

    part: Mapped[Part] = relationship(back_populates="markers")
