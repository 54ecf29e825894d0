"""C-scan images (UT amplitude/TOF/thickness, friction and tap maps) of a scan."""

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
    from .scan import Scan


class CScanKind(enum.StrEnum):
    amplitude = "amplitude"
    tof = "tof"
    thickness = "thickness"
    friction = "friction"
    tap_energy = "tap_energy"
    """Matrix-trace energy E_ε of a tap test (SPEC §5.11)."""
    tap_modal = "tap_modal"
    """Modal-conversion metric q of a tap test (SPEC §5.11)."""
    contact_time = "contact_time"


class CScan(Base):
    """A 2-D map of one NDT or surface quantity over the scanned area.

    Attributes:
        kind: Which quantity the map holds.
        image_digest: A rendered, colour-mapped image (PNG) for display.
        grid_digest: The values as an array file (``.npz``: grid, origin, spacing [m], unit).
        meta: Unit, value range, gates, colour map and grid geometry, JSON.
    """

    __tablename__ = "cscans"

    id: Mapped[str] = mapped_column(sa.String(32), primary_key=True, default=new_id)
    scan_id: Mapped[str] = mapped_column(
        sa.String(32), sa.ForeignKey("scans.id", ondelete="CASCADE"), index=True
    )
    session_id: Mapped[str | None] = mapped_column(
        sa.String(32), sa.ForeignKey("inspection_sessions.id", ondelete="CASCADE"), index=True
    )
    part_id: Mapped[str | None] = mapped_column(
        sa.String(32), sa.ForeignKey("parts.id", ondelete="CASCADE"), index=True
    )
    kind: Mapped[CScanKind] = mapped_column(
        sa.Enum(CScanKind, name="cscan_kind", native_enum=False, length=16), index=True
    )
    image_digest: Mapped[str | None] = mapped_column(
        sa.String(DIGEST_LENGTH), digest_fk(), index=True
    )
    grid_digest: Mapped[str | None] = mapped_column(
        sa.String(DIGEST_LENGTH), digest_fk(), index=True
    )
    meta: Mapped[dict[str, Any]] = mapped_column(sa.JSON, default=dict)
    created_at: Mapped[datetime] = mapped_column(default=utcnow, index=True)

    scan: Mapped[Scan] = relationship(back_populates="cscans")
