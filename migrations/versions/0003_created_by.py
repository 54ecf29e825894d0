"""Who did what: the user recorded on jobs (and a cancel), parts, sessions and captures.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-22 15:00:00
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

COLUMNS = {
    "jobs": ("created_by", "cancelled_by"),
    "parts": ("created_by",),
    "inspection_sessions": ("created_by",),
    "captures": ("created_by",),
}


def upgrade() -> None:
    for table, names in COLUMNS.items():
        with op.batch_alter_table(table) as batch:
            for name in names:
                batch.add_column(sa.Column(name, sa.String(64), nullable=True))


def downgrade() -> None:
    for table, names in COLUMNS.items():
        with op.batch_alter_table(table) as batch:
            for name in reversed(names):
                batch.drop_column(name)
