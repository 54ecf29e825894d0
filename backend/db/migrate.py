"""Run the Alembic migrations from Python, from any working directory.

Alembic owns the schema: the service, workers and CLI call :func:`upgrade` instead of
``create_all``. The migrations live in ``<repo>/migrations`` next to ``alembic.ini``.
"""

from __future__ import annotations

from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy.pool import NullPool

from .errors import DbError
from .session import make_engine, normalize_url

REPO_ROOT = Path(__file__).resolve().parents[2]
MIGRATIONS_DIR = REPO_ROOT / "migrations"
ALEMBIC_INI = REPO_ROOT / "alembic.ini"


def alembic_config(url: str) -> Config:
    """An Alembic config for ``url`` that finds the migrations wherever the cwd is.

    Args:
        url: Database URL (``postgresql://`` is rewritten to psycopg 3).

    Raises:
        DbError: The migrations directory is missing (an installation without the source tree).
    """
    if not (MIGRATIONS_DIR / "env.py").is_file():
        raise DbError(f"Alembic migrations not found at {MIGRATIONS_DIR}")
    cfg = Config(str(ALEMBIC_INI)) if ALEMBIC_INI.is_file() else Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    cfg.attributes["url"] = normalize_url(url).render_as_string(hide_password=False)
    # Leave the caller's logging alone (alembic.ini's [loggers] are for the alembic CLI).
    cfg.attributes["configure_logger"] = False
    return cfg


def upgrade(url: str, revision: str = "head") -> None:
    """Migrate the database at ``url`` up to ``revision`` (default: the newest)."""
    command.upgrade(alembic_config(url), revision)


def downgrade(url: str, revision: str) -> None:
    """Migrate the database at ``url`` down to ``revision`` (``"base"`` drops every table)."""
    command.downgrade(alembic_config(url), revision)


def current(url: str) -> str | None:
    """The revision the database at ``url`` is at, or ``None`` if it was never migrated."""
    engine = make_engine(url, poolclass=NullPool)
    try:
        with engine.connect() as conn:
            return MigrationContext.configure(conn).get_current_revision()
    finally:
        engine.dispose()


def head() -> str:
    """The newest revision in the migrations directory."""
    script = ScriptDirectory.from_config(alembic_config("sqlite://"))
    heads = script.get_heads()
    if len(heads) != 1:
        raise DbError(f"expected one migration head, found {heads}")
    return heads[0]


def is_up_to_date(url: str) -> bool:
    """Whether the database at ``url`` is at the newest revision."""
    return current(url) == head()


__all__ = ["alembic_config", "current", "downgrade", "head", "is_up_to_date", "upgrade"]
