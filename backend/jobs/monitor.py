"""The heartbeat monitor: no job is left ``running`` after its worker has gone.

Every ``interval`` it looks for running jobs whose heartbeat is older than
``settings.heartbeat_timeout_s`` and hands each to :func:`lifecycle.recover` (re-queue while
attempts remain, else fail with ``worker stopped responding (no heartbeat for N s)``). With
``enforce_timeouts`` it also fails jobs past their time limit plus a grace period (the
dramatiq backend, whose workers it cannot kill; the inline pool kills its own).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

from sqlalchemy.orm import Session, sessionmaker

from backend.core.settings import Settings
from backend.db import Job, JobState

from . import lifecycle
from .events import EventPublisher, state_event

log = logging.getLogger(__name__)


def timeout_grace_s(settings: Settings) -> float:
    """Time a job past its limit gets to stop by itself before it is failed or killed, in [s]."""
    return max(2.0, 2.0 * settings.heartbeat_interval_s)


def no_heartbeat_reason(settings: Settings) -> str:
    return f"worker stopped responding (no heartbeat for {settings.heartbeat_timeout_s:g} s)"


class HeartbeatMonitor:
    """A daemon thread sweeping for dead and overdue jobs.

    Args:
        settings: Heartbeat timeout, default job timeout.
        session_factory: Database sessions.
        events: Where the resulting state events go.
        on_requeue: Called with the id of every job put back in the queue (to re-enqueue it).
        enforce_timeouts: Also fail jobs past their time limit.
    """

    def __init__(
        self,
        *,
        settings: Settings,
        session_factory: sessionmaker[Session],
        events: EventPublisher,
        on_requeue: Callable[[str], None],
        enforce_timeouts: bool,
    ) -> None:
        self.settings = settings
        self._factory = session_factory
        self._events = events
        self._on_requeue = on_requeue
        self._enforce_timeouts = enforce_timeouts
        self.interval_s = min(5.0, settings.heartbeat_interval_s, settings.heartbeat_timeout_s / 3)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(
            target=self._loop, name="job-heartbeat-monitor", daemon=True
        )
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10.0)
            self._thread = None

    def _loop(self) -> None:
        while not self._stop.wait(self.interval_s):
            try:
                self.sweep()
            except Exception:  # keep sweeping after a database hiccup
                log.exception("heartbeat sweep failed")

    def sweep(self) -> list[Job]:
        """One pass; returns the jobs it changed."""
        changed: list[Job] = []
        stale = lifecycle.stale_jobs(
            self._factory, heartbeat_timeout_s=self.settings.heartbeat_timeout_s
        )
        for job_id, attempt, _silence in stale:
            job = lifecycle.recover(
                self._factory,
                job_id=job_id,
                attempt=attempt,
                reason=no_heartbeat_reason(self.settings),
            )
            if job is not None:
                changed.append(job)
        if self._enforce_timeouts:
            overdue = lifecycle.overdue_jobs(
                self._factory,
                default_timeout_s=self.settings.job_timeout_s,
                grace_s=timeout_grace_s(self.settings),
            )
            for job_id, attempt, _worker, limit in overdue:
                job = lifecycle.fail(
                    self._factory,
                    job_id=job_id,
                    attempt=attempt,
                    error=f"timed out after {limit:g} s",
                )
                if job is not None:
                    changed.append(job)
        for job in changed:
            self._events.publish(state_event(job))
            if job.state == JobState.queued:
                self._on_requeue(job.id)
        return changed
