"""`hullscan run`: the API, the 3D viewer and (inline mode) the job workers in one command."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Annotated, Any

import typer

log = logging.getLogger("hullscan")


def _settings(**overrides: Any) -> Any:
    from backend.core.settings import Settings

    return Settings(**{k: v for k, v in overrides.items() if v is not None})


def run(
    host: Annotated[str | None, typer.Option(help="API bind address [default 127.0.0.1].")] = None,
    port: Annotated[int | None, typer.Option(help="API port [default 8000].")] = None,
    viewer_port: Annotated[int | None, typer.Option(help="3D viewer port [default 8080].")] = None,
    data_dir: Annotated[
        Path | None, typer.Option(help="SQLite file and artifacts [default ./data].")
    ] = None,
    viewer: Annotated[bool, typer.Option(help="Start the 3D operator viewer.")] = True,
    log_level: Annotated[str, typer.Option(help="uvicorn log level.")] = "info",
) -> None:
    """Serve the REST API (with the job workers) and the 3D operator viewer.

    On the embedded defaults this is a complete cell: SQLite under ./data, an
    in-process pool of worker processes and the simulated UR10e cell.
    """
    import uvicorn

    from backend.api import create_app
    from backend.db import upgrade

    settings = _settings(api_host=host, api_port=port, viewer_port=viewer_port, data_dir=data_dir)
    refusal = exposure_refusal(settings)
    if refusal:
        typer.echo(f"hullscan run: {refusal}", err=True)
        raise typer.Exit(2)
    cell = open_cell(settings)
    logging.basicConfig(
        level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    upgrade(settings.resolved_database_url)
    viewer_handle = None
    if viewer:
        from backend.api import viewer_token
        from frontend.viewer import start_viewer

        viewer_handle = start_viewer(
            settings,
            token=(lambda: viewer_token(settings)) if settings.auth_enabled else None,
            cell=cell,
        )
    api = f"http://{settings.api_host}:{settings.api_port}"
    typer.echo(f"hullscan API     {api}  (OpenAPI at {api}/docs)")
    if viewer_handle is not None:
        typer.echo(f"hullscan viewer  {api}/viewer/  (operators log in at {api}/login)")
    auth = (
        f"{len(settings.users) + len(settings.auth_tokens)} users"
        if settings.auth_enabled
        else "off (loopback only)"
    )
    typer.echo(f"authentication   {auth}")
    typer.echo(f"database         {settings.resolved_database_url}")
    typer.echo(f"job backend      {settings.job_backend}")
    typer.echo(f"cell             {settings.cell}")
    try:
        uvicorn.run(
            create_app(settings, cell=cell),
            host=settings.api_host,
            port=settings.api_port,
            log_level=log_level,
        )
    finally:
        if viewer_handle is not None:
            viewer_handle.stop()


def open_cell(settings: Any) -> Any:
    """The cell ``settings.cell`` names; a cell this build lacks ends the command (exit 2)."""
    from backend.hardware import CellUnavailableError, unavailable_cell

    if settings.cell == "sim":
        from sim.provider import SimCellProvider

        return SimCellProvider()
    exc: CellUnavailableError = unavailable_cell(settings.cell)
    typer.echo(f"hullscan: {exc.message}", err=True)
    raise typer.Exit(2)


def exposure_refusal(settings: Any) -> str | None:
    """Why ``settings`` must not be served (None when they may).

    The API may bind elsewhere than loopback only with users configured. The viser server
    behind ``/viewer`` has no credential check of its own, so it always stays on loopback.
    """
    from backend.core.settings import LOOPBACK_HOSTS

    if settings.viewer_host not in LOOPBACK_HOSTS:
        return (
            f"the 3D viewer must listen on a loopback address, not {settings.viewer_host!r}: "
            "browsers reach it through the API at /viewer/, which checks their login"
        )
    if settings.api_host not in LOOPBACK_HOSTS and not settings.auth_enabled:
        return (
            f"binding the API to {settings.api_host!r} lets other machines drive the cell: "
            "configure users first (HULLSCAN_USERS; `hullscan users add NAME --role operator`)"
        )
    return None


def register(app: typer.Typer) -> None:
    """Attach the server commands to the root app."""
    app.command("run")(run)
