"""Application factory: wires settings, database, artifact store and job backend into FastAPI."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

import anyio.to_thread
from fastapi import FastAPI

from backend import __version__
from backend.core.settings import Settings, get_settings
from backend.hardware import CellProvider, unavailable_cell

from .deps import Services
from .middleware import BodyLimitMiddleware, RequestIdMiddleware
from .problems import install_problem_handlers
from .routes import health


def open_cell(settings: Settings) -> CellProvider:
    """The cell ``settings.cell`` names (the app factory is the API process's wiring).

    Raises:
        CellUnavailableError: This build cannot provide it (``ur``).
    """
    if settings.cell == "sim":
        from sim.provider import SimCellProvider

        return SimCellProvider()
    raise unavailable_cell(settings.cell)


def build_services(settings: Settings, cell: CellProvider | None = None) -> Services:
    """Open the database, artifact store, job backend and cell described by ``settings``."""
    from backend.db import make_engine, make_session_factory
    from backend.jobs import make_backend
    from backend.storage import ArtifactStore

    cell = cell or open_cell(settings)

    settings.data_dir.mkdir(parents=True, exist_ok=True)
    engine = make_engine(settings.resolved_database_url)
    session_factory = make_session_factory(engine)
    store = ArtifactStore.from_settings(settings)
    jobs = make_backend(settings=settings, session_factory=session_factory)
    return Services(
        settings=settings, session_factory=session_factory, store=store, jobs=jobs, cell=cell
    )


def create_app(
    settings: Settings | None = None,
    *,
    start_jobs: bool = True,
    cell: CellProvider | None = None,
) -> FastAPI:
    """The hullscan REST API.

    Args:
        settings: Configuration; read from the environment when omitted.
        start_jobs: Start the job backend (inline workers, heartbeat monitor) with the app.
        cell: The cell; the one ``settings.cell`` names when omitted.

    Raises:
        CellUnavailableError: ``settings.cell`` cannot be provided by this build.
    """
    settings = settings or get_settings()
    cell = cell or open_cell(settings)  # refused here, at start-up, not at the first job

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        # Blocking routes run in anyio's thread pool; 40 threads contending for the GIL
        # starve the event loop, so health and streams wait behind the writes.
        anyio.to_thread.current_default_thread_limiter().total_tokens = settings.api_threads
        services = build_services(settings, cell)
        app.state.services = services
        if start_jobs:
            services.jobs.start()
        try:
            yield
        finally:
            if start_jobs:
                services.jobs.stop()

    app = FastAPI(
        title="hullscan",
        version=__version__,
        summary="Robotic NDT inspection of large parts without a digital twin",
        lifespan=lifespan,
    )
    install_problem_handlers(app)
    # Added last = outermost: the id exists before the body limit can answer.
    app.add_middleware(BodyLimitMiddleware, max_bytes=settings.max_json_body_bytes)
    app.add_middleware(RequestIdMiddleware)
    app.include_router(health.router)
    _include_resource_routers(app)
    _mount_operator_pages(app)
    return app


def _include_resource_routers(app: FastAPI) -> None:
    from .deps import ReadAuth
    from .routes import (
        artifacts,
        auth,
        captures,
        exports,
        jobs,
        parts,
        recordings,
        reports,
        sessions,
        sim,
        viewer,
    )

    app.include_router(auth.router, prefix="/api/v1")
    for module in (parts, sessions, captures, recordings, jobs, artifacts, sim, exports, reports):
        app.include_router(module.router, prefix="/api/v1", dependencies=[ReadAuth])
    app.include_router(viewer.router)


def _mount_operator_pages(app: FastAPI) -> None:
    """The static pages at ``/`` (they call this same API from the browser)."""
    from frontend import mount_static

    mount_static(app)
