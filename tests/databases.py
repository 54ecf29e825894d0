"""Migrated test databases: every test that asks for ``db_url`` or ``factory`` runs twice, on a
SQLite file and on a private PostgreSQL schema (marked ``postgres``).

A pytest plugin (``pytest_plugins`` in tests/conftest.py), so the database, job and API tests
share one definition; :func:`migrated_factory` serves tests that build their own database.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy.orm import Session, sessionmaker

from backend.db.migrate import upgrade
from backend.db.session import make_engine, make_session_factory


def migrated_factory(url: str) -> sessionmaker[Session]:
    """Run the Alembic migrations on ``url`` and return a session factory for it."""
    upgrade(url)
    return make_session_factory(make_engine(url))


@pytest.fixture(params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def db_url(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    """An empty database: a SQLite file, or a fresh PostgreSQL schema."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'hullscan.db'}"
    url: str = request.getfixturevalue("postgres_schema_url")
    return url


@pytest.fixture
def factory(db_url: str) -> Iterator[sessionmaker[Session]]:
    """A session factory on ``db_url`` migrated to head; its engine is disposed afterwards."""
    f = migrated_factory(db_url)
    try:
        yield f
    finally:
        f.kw["bind"].dispose()
