"""`hullscan db` commands: apply, revert and inspect the Alembic migrations."""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated

import typer

app = typer.Typer(no_args_is_help=True, rich_markup_mode=None)

UrlOption = Annotated[
    str | None,
    typer.Option(
        "--url",
        help="Database URL [default: HULLSCAN_DATABASE_URL or sqlite:///<data_dir>/hullscan.db].",
    ),
]


def _url(url: str | None) -> str:
    if url:
        return url
    from backend.core.settings import get_settings

    return get_settings().resolved_database_url


def _shown(url: str) -> str:
    from backend.db import normalize_url

    return normalize_url(url).render_as_string(hide_password=True)


def _fail(exc: Exception) -> typer.Exit:
    typer.echo(f"error: {exc}", err=True)
    return typer.Exit(code=1)


def _migrate(url: str | None, revision: str, step: Callable[[str, str], None]) -> None:
    """Run ``step(url, revision)`` and report the revision the database is at afterwards."""
    from backend.db import migrate

    target = _url(url)
    try:
        step(target, revision)
        now = migrate.current(target)
    except Exception as exc:
        raise _fail(exc) from exc
    typer.echo(f"{_shown(target)}: at revision {now or 'base'}")


@app.command()
def upgrade(
    url: UrlOption = None,
    revision: Annotated[str, typer.Option(help="Target revision.")] = "head",
) -> None:
    """Migrate the database up to REVISION (default: the newest)."""
    from backend.db import migrate

    _migrate(url, revision, migrate.upgrade)


@app.command()
def downgrade(
    revision: Annotated[str, typer.Argument(help="Target revision ('base' drops every table).")],
    url: UrlOption = None,
) -> None:
    """Migrate the database down to REVISION."""
    from backend.db import migrate

    _migrate(url, revision, migrate.downgrade)


@app.command()
def current(url: UrlOption = None) -> None:
    """Print the database's revision and whether it is up to date."""
    from backend.db import migrate

    target = _url(url)
    try:
        now = migrate.current(target)
        newest = migrate.head()
    except Exception as exc:
        raise _fail(exc) from exc
    state = "up to date" if now == newest else f"behind head {newest}"
    typer.echo(f"{_shown(target)}: {now or 'base (never migrated)'} ({state})")
