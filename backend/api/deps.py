"""Dependency aliases shared by the routers (``SessionDep``, ``ServicesDep``, ``WriteAuth``)."""

from __future__ import annotations

import hmac
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated, Any

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session, sessionmaker

from backend.core.settings import Settings

if TYPE_CHECKING:
    from backend.storage import ArtifactStore


@dataclass
class Services:
    """Process-wide services built once by the app's lifespan."""

    settings: Settings
    session_factory: sessionmaker[Session]
    store: ArtifactStore
    jobs: Any  # backend.jobs.engine.JobBackend (kept loose to avoid an import cycle)


def get_services(request: Request) -> Services:
    services: Services = request.app.state.services
    return services


ServicesDep = Annotated[Services, Depends(get_services)]


def get_db(services: ServicesDep) -> Iterator[Session]:
    with services.session_factory() as session:
        yield session


SessionDep = Annotated[Session, Depends(get_db)]

_bearer = HTTPBearer(auto_error=False)


def require_write_token(
    services: ServicesDep,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> None:
    """Writes need ``Authorization: Bearer <token>`` when ``auth_tokens`` is configured."""
    tokens = services.settings.auth_tokens
    if not tokens:
        return
    given = credentials.credentials if credentials else ""
    if not any(hmac.compare_digest(given, t) for t in tokens):
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            "a valid bearer token is required for this request",
            headers={"WWW-Authenticate": "Bearer"},
        )


WriteAuth = Depends(require_write_token)
