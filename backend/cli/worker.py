"""`hullscan worker`: dramatiq worker processes that run queued jobs from Redis."""

from __future__ import annotations

import logging
from typing import Annotated

import typer


def worker(
    processes: Annotated[int, typer.Option(min=1, max=64, help="Worker processes.")] = 1,
    threads: Annotated[int, typer.Option(min=1, max=64, help="Job threads per process.")] = 1,
    queue: Annotated[
        str | None,
        typer.Option(help="Queue to consume [default $HULLSCAN_JOB_QUEUE or 'hullscan']."),
    ] = None,
) -> None:
    """Run jobs submitted to an API started with HULLSCAN_JOB_BACKEND=dramatiq.

    Uses HULLSCAN_DATABASE_URL, HULLSCAN_BROKER_URL and HULLSCAN_ARTIFACT_DIR like the API
    (they must name the same database, Redis and artifact store). Processes that die are
    restarted; SIGTERM/Ctrl-C stops them.
    """
    from backend.core.settings import get_settings
    from backend.jobs import default_queue_name, run_worker

    from .serve import open_cell

    logging.basicConfig(
        level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    settings = get_settings()
    open_cell(settings)  # a cell this build lacks is refused before any process starts
    name = queue or default_queue_name()
    typer.echo(
        f"hullscan worker: {processes} process(es) x {threads} thread(s) on queue {name!r}, "
        f"broker {settings.broker_url}, database {settings.resolved_database_url}, "
        f"cell {settings.cell}"
    )
    raise typer.Exit(
        run_worker(settings=settings, processes=processes, threads=threads, queue_name=name)
    )


def register(app: typer.Typer) -> None:
    """Attach ``worker`` to the root app."""
    app.command("worker")(worker)


def main() -> None:
    """``python -m backend.cli.worker`` (the same as ``hullscan worker``)."""
    app = typer.Typer(add_completion=False)
    register(app)
    app()


if __name__ == "__main__":
    main()
