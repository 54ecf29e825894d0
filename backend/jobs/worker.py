"""What a job worker process opens when it starts: job kinds, cell, database and artifact store.

The inline pool's worker processes and the dramatiq processes of ``hullscan worker`` both
start through :func:`worker_services`, so every process that runs jobs knows the same kinds
and writes to a store with the same limits as the API's
(:meth:`~backend.storage.ArtifactStore.from_settings`).
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

from sqlalchemy.orm import Session, sessionmaker

from backend.core.settings import Settings
from backend.db import make_engine, make_session_factory
from backend.hardware import CellProvider, unavailable_cell
from backend.storage import ArtifactStore

from .context import install_cell, use_cell_factory
from .kinds import load_kinds

LOG_FORMAT = "%(asctime)s %(name)s %(levelname)s %(message)s"
"""Log line format of worker processes."""


def open_cell(settings: Settings) -> CellProvider:
    """The cell ``settings.cell`` names: the wiring of the processes that run jobs.

    Raises:
        CellUnavailableError: The cell cannot be provided by this build (``ur``).
    """
    if settings.cell == "sim":
        from sim.provider import SimCellProvider

        return SimCellProvider()
    raise unavailable_cell(settings.cell)


use_cell_factory(open_cell)


@dataclass(frozen=True)
class WorkerServices:
    """The services a worker process hands to the jobs it runs.

    Attributes:
        settings: The worker's settings.
        session_factory: Database sessions of this process.
        store: The artifact store at ``settings.artifact_dir``, limited to
            ``settings.max_upload_bytes`` per artifact.
        cell: The cell the jobs drive (``settings.cell``), also this process's cell.
    """

    settings: Settings
    session_factory: sessionmaker[Session]
    store: ArtifactStore
    cell: CellProvider


@contextmanager
def worker_services(
    settings: Settings, *, database_url: str | None = None
) -> Iterator[WorkerServices]:
    """Set up a worker process: logging, the registered job kinds, database and store.

    Args:
        settings: The worker's settings.
        database_url: Database to open; ``settings.resolved_database_url`` when omitted (the
            inline pool passes the URL its API process is bound to).

    Yields:
        The services; the database engine is disposed of on exit.

    Raises:
        CellUnavailableError: ``settings.cell`` cannot be provided by this build.
    """
    logging.basicConfig(level=logging.INFO, format=LOG_FORMAT)
    cell = open_cell(settings)
    install_cell(cell)
    load_kinds()
    engine = make_engine(database_url or settings.resolved_database_url)
    try:
        yield WorkerServices(
            settings=settings,
            session_factory=make_session_factory(engine),
            store=ArtifactStore.from_settings(settings),
            cell=cell,
        )
    finally:
        engine.dispose()
