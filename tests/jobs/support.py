"""Helpers shared by the job-engine tests: settings, waiting for job states and events."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

from sqlalchemy.orm import Session, sessionmaker

from backend.core.settings import Settings
from backend.db.models import Job
from backend.jobs.events import Event, Subscription, is_final

T = TypeVar("T")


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


async def collect_events(sub: Subscription, timeout: float, poll: float) -> list[Event]:
    """A subscription's events until one with a final state, or until ``timeout`` [s]."""
    events: list[Event] = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        event = await sub.get(poll)
        if event is not None:
            events.append(event)
            if is_final(event):
                break
    return events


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
