"""Shared fixtures: external services that tests skip without, or fail without in CI.

The migrated databases (``db_url``, ``factory``) come from the plugin :mod:`tests.databases`.

With ``HULLSCAN_REQUIRE_SERVICES=1`` (set by ``.ci/run``) a missing PostgreSQL,
Redis or Chromium fails the run instead of skipping it.
"""

from __future__ import annotations

import os
import shutil
import socket
import uuid
from collections.abc import Iterator
from urllib.parse import urlparse

import pytest

pytest_plugins = ["tests.databases"]

POSTGRES_URL = os.environ.get(
    "HULLSCAN_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/test"
)
REDIS_URL = os.environ.get("HULLSCAN_TEST_REDIS_URL", "redis://127.0.0.1:6379/15")
CHROMIUM = os.environ.get("HULLSCAN_TEST_CHROMIUM", "/usr/bin/chromium")


def services_required() -> bool:
    return os.environ.get("HULLSCAN_REQUIRE_SERVICES", "").lower() in {"1", "true", "yes"}


def missing_service(what: str) -> None:
    """Skip the test, or fail it when services are required."""
    if services_required():
        pytest.fail(f"{what} is required (HULLSCAN_REQUIRE_SERVICES=1) but unavailable")
    pytest.skip(f"{what} unavailable; skipped (set HULLSCAN_REQUIRE_SERVICES=1 to fail instead)")


def _reachable(url: str, default_port: int) -> bool:
    u = urlparse(url.replace("+psycopg", ""))
    try:
        with socket.create_connection((u.hostname or "127.0.0.1", u.port or default_port), 1.0):
            return True
    except OSError:
        return False


@pytest.fixture(scope="session")
def postgres_url() -> str:
    """URL of a reachable PostgreSQL server (database ``test``)."""
    if not _reachable(POSTGRES_URL, 5432):
        missing_service(f"PostgreSQL at {POSTGRES_URL}")
    return POSTGRES_URL


@pytest.fixture
def postgres_schema_url(postgres_url: str) -> Iterator[str]:
    """A PostgreSQL URL whose connections use a fresh, private schema dropped afterwards."""
    import sqlalchemy as sa

    schema = f"t_{uuid.uuid4().hex[:12]}"
    engine = sa.create_engine(postgres_url)
    with engine.begin() as conn:
        conn.execute(sa.text(f'CREATE SCHEMA "{schema}"'))
    sep = "&" if "?" in postgres_url else "?"
    try:
        yield f"{postgres_url}{sep}options=-csearch_path%3D{schema}"
    finally:
        with engine.begin() as conn:
            conn.execute(sa.text(f'DROP SCHEMA "{schema}" CASCADE'))
        engine.dispose()


@pytest.fixture(scope="session")
def redis_url() -> str:
    """URL of a reachable Redis server (a test database index)."""
    if not _reachable(REDIS_URL, 6379):
        missing_service(f"Redis at {REDIS_URL}")
    return REDIS_URL


@pytest.fixture(scope="session")
def chromium_path() -> str:
    """Path of the system Chromium for browser tests."""
    if not (os.path.exists(CHROMIUM) or shutil.which("chromium")):
        missing_service(f"Chromium at {CHROMIUM}")
    return CHROMIUM
