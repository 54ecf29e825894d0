"""Helpers shared by the job-engine tests: migrated databases, settings, waiting."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

from sqlalchemy.orm import Session, sessionmaker

from backend.core.settings import Settings
from backend.db.migrate import upgrade
from backend.db.models import Job
from backend.db.session import make_engine, make_session_factory

T = TypeVar("T")


def migrated_factory(url: str) -> sessionmaker[Session]:
    """Run the Alembic migrations on ``url`` and return a session factory for it."""
    upgrade(url)
    return make_session_factory(make_engine(url))


def fast_settings(data_dir: Path, database_url: str, **overrides: object) -> Settings:
    """Settings with short heartbeats so failure handling shows within seconds."""
    values: dict[str, object] = {
        "data_dir": data_dir,
        "database_url": database_url,
        "job_workers": 2,
        "heartbeat_interval_s": 0.2,
        "heartbeat_timeout_s": 1.5,
        "job_max_attempts": 2,
        "job_timeout_s": 60.0,
    }
    values.update(overrides)
    return Settings(**values)  # type: ignore[arg-type]


def wait_for(predicate: Callable[[], T | None], timeout: float, what: str, poll: float = 0.05) -> T:
    """Poll ``predicate`` until it returns something truthy; fail after ``timeout`` [s]."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(poll)


def load(factory: sessionmaker[Session], job_id: str) -> Job:
    with factory() as session:
        job = session.get(Job, job_id)
        assert job is not None
        session.expunge(job)
        return job


def wait_state(
    factory: sessionmaker[Session], job_id: str, states: set[str], timeout: float
) -> Job:
    """Wait until the job is in one of ``states``."""
    return wait_for(
        lambda: j if (j := load(factory, job_id)).state in states else None,
        timeout,
        f"job {job_id} to reach {sorted(states)}",
    )
