"""`hullscan artifacts` commands: housekeeping of the artifact store (``gc``)."""

from __future__ import annotations

import re
from typing import Annotated

import typer

app = typer.Typer(no_args_is_help=True, rich_markup_mode=None)

_UNITS = {"": 1.0, "s": 1.0, "m": 60.0, "h": 3600.0, "d": 86400.0}


def parse_duration(text: str) -> float:
    """Seconds of a duration such as ``90``, ``90s``, ``30m``, ``6h`` or ``2d``.

    Raises:
        typer.BadParameter: Not a number with one of those units.
    """
    match = re.fullmatch(r"\s*(\d+(?:\.\d+)?)\s*([smhd]?)\s*", text.lower())
    if match is None:
        raise typer.BadParameter(f"{text!r} is not a duration like 90s, 30m, 6h or 2d")
    return float(match.group(1)) * _UNITS[match.group(2)]


@app.command()
def gc(
    older_than: Annotated[
        str,
        typer.Option(
            "--older-than",
            help="Remove only files at least this old (90s, 30m, 6h, 2d): longer than a "
            "write takes from storing its bytes to committing its row.",
        ),
    ] = "24h",
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="Only list what would be removed.")
    ] = False,
    url: Annotated[
        str | None,
        typer.Option("--url", help="Database URL [default: HULLSCAN_DATABASE_URL]."),
    ] = None,
) -> None:
    """Delete the files of the artifact store that no row references (left by failed writes)."""
    import sqlalchemy as sa

    from backend.core.settings import get_settings
    from backend.db import Job, make_engine
    from backend.storage import ArtifactStore, remove_unreferenced

    grace_s = parse_duration(older_than)
    settings = get_settings()
    store = ArtifactStore.from_settings(settings)
    engine = make_engine(url or settings.resolved_database_url)
    column = Job.metadata.tables["artifacts"].c.digest  # the models share one metadata

    def referenced(digests: list[str]) -> set[str]:
        with engine.connect() as conn:
            rows = conn.execute(sa.select(column).where(column.in_(digests)))
            return {str(d) for (d,) in rows}

    try:
        report = remove_unreferenced(store, referenced, older_than_s=grace_s, dry_run=dry_run)
    except Exception as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=1) from exc
    finally:
        engine.dispose()
    verb = "would remove" if dry_run else "removed"
    for digest in report.removed:
        typer.echo(f"{verb} {digest}")
    typer.echo(
        f"{report.scanned} files scanned, {verb} {len(report.removed)} without a row, "
        f"kept {report.kept_recent} younger than {older_than}"
    )
