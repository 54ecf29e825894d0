"""Declarative base, naming convention and shared column helpers."""

from __future__ import annotations

import uuid
from datetime import UTC, datetime
from typing import Any, ClassVar

import sqlalchemy as sa
from sqlalchemy import event
from sqlalchemy.orm import DeclarativeBase
from sqlalchemy.orm.attributes import set_committed_value

from backend.core.clock import as_utc

# Explicit constraint names so Alembic migrations are identical on SQLite and PostgreSQL.
NAMING_CONVENTION = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}

DIGEST_LENGTH = 64
"""Length of an artifact reference: a sha256 digest as lowercase hex."""


class UtcDateTime(sa.types.TypeDecorator[datetime]):
    """A ``TIMESTAMP WITH TIME ZONE`` that always comes back timezone-aware in UTC.

    PostgreSQL keeps the offset itself; SQLite has no time zones, so values are stored as
    naive UTC and marked UTC again when read. Naive datetimes handed in are taken as UTC.
    """

    impl = sa.DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: sa.Dialect) -> datetime | None:
        utc = as_utc(value)
        if utc is None or dialect.name != "sqlite":
            return utc
        return utc.replace(tzinfo=None)

    def process_result_value(self, value: datetime | None, dialect: sa.Dialect) -> datetime | None:
        return as_utc(value)


class Base(DeclarativeBase):
    metadata = sa.MetaData(naming_convention=NAMING_CONVENTION)
    type_annotation_map: ClassVar[dict[Any, Any]] = {
        dict: sa.JSON,
        list: sa.JSON,
        datetime: UtcDateTime,
    }


def new_id() -> str:
    """A random UUID4 as 32 lowercase hex characters (the primary key of every row)."""
    return uuid.uuid4().hex


@event.listens_for(Base, "load", propagate=True)
def _aware_on_load(target: Any, _context: Any) -> None:
    _make_aware(target, None)


@event.listens_for(Base, "refresh", propagate=True)
def _aware_on_refresh(target: Any, _context: Any, attrs: Any) -> None:
    _make_aware(target, attrs)


def _make_aware(target: Any, attrs: Any) -> None:
    """Mark naive datetimes of ``DateTime(timezone=True)`` columns as UTC after a load.

    Covers models that declare plain ``sa.DateTime(timezone=True)`` (the job table) on
    SQLite, which returns such columns naive; :class:`UtcDateTime` columns are already aware.
    """
    mapper = sa.inspect(type(target))
    state = sa.inspect(target)
    for prop in mapper.column_attrs:
        if attrs is not None and prop.key not in attrs:
            continue
        col_type = prop.columns[0].type
        if isinstance(col_type, sa.DateTime) and col_type.timezone:
            value = state.dict.get(prop.key)
            if isinstance(value, datetime) and value.tzinfo is None:
                set_committed_value(target, prop.key, value.replace(tzinfo=UTC))
