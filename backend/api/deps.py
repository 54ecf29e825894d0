"""Dependency and parameter aliases shared by the routers (``SessionDep``, ``IdPath`` ...)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, Path, Query, Request
from sqlalchemy.orm import Session, sessionmaker

from backend.core.settings import Settings
from backend.hardware import CellProvider
from backend.jobs import JobBackend
from backend.storage import ArtifactStore

from .auth import require_operator, require_reader
from .schemas import IdStr


@dataclass
class Services:
    """Process-wide services built once by the app's lifespan.

    Attributes:
        settings: The service's settings.
        session_factory: Database sessions of the API process.
        store: The artifact store (limited to ``settings.max_upload_bytes`` per artifact).
        jobs: The job backend that runs submitted jobs and carries their events.
        cell: The cell (``settings.cell``): its scenes for the routes.
    """

    settings: Settings
    session_factory: sessionmaker[Session]
    store: ArtifactStore
    jobs: JobBackend
    cell: CellProvider


def get_services(request: Request) -> Services:
    services: Services = request.app.state.services
    return services


ServicesDep = Annotated[Services, Depends(get_services)]


def get_db(services: ServicesDep) -> Iterator[Session]:
    with services.session_factory() as session:
        yield session


SessionDep = Annotated[Session, Depends(get_db)]

MAX_OFFSET = 2**63 - 1
"""Largest list offset: what an SQL OFFSET (a signed 64-bit integer) can hold."""
OffsetQuery = Annotated[
    int, Query(ge=0, le=MAX_OFFSET, description="Rows to skip (at most 2^63 − 1).")
]

IdPath = Annotated[IdStr, Path(description="A row id (32 hex characters).")]
"""A row id in the path: a 422, not a database error, for NUL or more than 32 characters."""
IdQuery = Annotated[IdStr | None, Query(description="Only rows of this id.")]
"""An optional filter by a row id."""

WriteAuth = Depends(require_operator)
"""Changes need an operator when auth is on (``backend.api.auth``)."""
ReadAuth = Depends(require_reader)
"""Reads need any configured user when auth is on."""
