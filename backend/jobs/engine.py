"""Choosing and building the job backend (``settings.job_backend``).

Both backends offer the same small interface: ``start()``, ``stop()``, ``enqueue(job_id)`` and
``events`` (an :class:`~backend.jobs.events.EventBus`).
"""

from __future__ import annotations

from typing import Protocol

from sqlalchemy.orm import Session, sessionmaker

from backend.core.settings import Settings

from .errors import JobError
from .events import EventBus
from .kinds import load_kinds


class JobBackend(Protocol):
    """Runs queued jobs somewhere and carries their events."""

    @property
    def events(self) -> EventBus:
        """Where this backend's job events are published and subscribed."""
        ...

    def start(self) -> None:
        """Start workers/monitor; jobs left queued by an earlier run get picked up."""
        ...

    def stop(self) -> None:
        """Stop workers/monitor (idempotent)."""
        ...

    def enqueue(self, job_id: str) -> None:
        """Hand a freshly committed queued job to the workers."""
        ...


def make_backend(*, settings: Settings, session_factory: sessionmaker[Session]) -> JobBackend:
    """The backend named by ``settings.job_backend``.

    Its worker processes open their own database sessions and artifact store
    (:func:`~backend.jobs.worker.worker_services`).

    Args:
        settings: Service settings.
        session_factory: Database sessions of this process.

    Raises:
        JobError: Unknown backend name.
    """
    load_kinds()
    if settings.job_backend == "inline":
        from .inline import InlineBackend

        return InlineBackend(settings=settings, session_factory=session_factory)
    if settings.job_backend == "dramatiq":
        from .dramatiq_backend import DramatiqBackend

        return DramatiqBackend(settings=settings, session_factory=session_factory)
    raise JobError(f"unknown job backend {settings.job_backend!r}; use 'inline' or 'dramatiq'")
