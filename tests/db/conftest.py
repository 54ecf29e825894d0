"""Database fixtures: one session on the migrated database of ``factory`` (tests/conftest.py)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from sqlalchemy.orm import Session, sessionmaker


@pytest.fixture
def db(factory: sessionmaker[Session]) -> Iterator[Session]:
    """One session; the test commits when it wants rows to persist."""
    with factory() as session:
        yield session
