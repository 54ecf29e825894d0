"""Engine and session factories for SQLite and PostgreSQL.

SQLite is the single-machine default (API, inline workers and CLI share one file), so every
connection turns foreign keys on, uses WAL (readers never block the writer) and waits on a
busy timeout instead of failing. Transactions start with ``BEGIN IMMEDIATE``: a deferred
transaction that reads and then writes can fail at once with ``database is locked`` when
another process committed in between (the busy handler is not consulted for that upgrade);
taking the write lock up front makes concurrent writers queue on the timeout instead.

PostgreSQL goes through psycopg 3 (``postgresql+psycopg://``); plain ``postgresql://`` and
``postgres://`` URLs are rewritten to that driver.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import sqlalchemy as sa
from sqlalchemy import event
from sqlalchemy.engine import URL, Engine, make_url
from sqlalchemy.orm import Session, sessionmaker
from sqlalchemy.pool import StaticPool

from .errors import DbError

SQLITE_BUSY_TIMEOUT_S = 30.0
"""How long a SQLite connection waits for another writer before giving up, in [s]."""


def normalize_url(url: str | URL) -> URL:
    """Parse a database URL and pick the driver hullscan uses for it.

    Args:
        url: A SQLAlchemy URL. ``postgresql://``, ``postgres://`` and
            ``postgresql+psycopg2://`` become ``postgresql+psycopg://``; ``sqlite://`` URLs
            are kept.

    Returns:
        The parsed URL.

    Raises:
        DbError: The URL cannot be parsed or names a backend other than SQLite/PostgreSQL.
    """
    text = url.render_as_string(hide_password=False) if isinstance(url, URL) else str(url)
    if text.startswith("postgres://"):
        text = "postgresql://" + text[len("postgres://") :]
    try:
        parsed = make_url(text)
    except Exception as exc:  # sqlalchemy raises ArgumentError with a terse message
        raise DbError(f"invalid database URL {text!r}: {exc}") from exc
    backend = parsed.get_backend_name()
    if backend == "postgresql":
        return parsed.set(drivername="postgresql+psycopg")
    if backend == "sqlite":
        return parsed
    raise DbError(
        f"unsupported database backend {backend!r} in URL {parsed!s}; "
        "use sqlite:///path/to/file.db or postgresql+psycopg://user@host/db"
    )


def is_sqlite(url: str | URL) -> bool:
    """Whether ``url`` names a SQLite database."""
    return normalize_url(url).get_backend_name() == "sqlite"


def _sqlite_is_memory(url: URL) -> bool:
    return url.database in (None, "", ":memory:") or "mode=memory" in str(url)


def make_engine(url: str | URL, *, echo: bool = False, **engine_kwargs: Any) -> Engine:
    """Create an engine with hullscan's connection settings.

    Args:
        url: Database URL (see :func:`normalize_url`). For a SQLite file the parent directory
            is created. ``sqlite://`` (in memory) shares one connection across threads.
        echo: Log every SQL statement.
        **engine_kwargs: Passed to :func:`sqlalchemy.create_engine` (e.g. ``poolclass``).

    Returns:
        The engine. SQLite connections have ``foreign_keys=ON``, ``journal_mode=WAL``
        (files only) and ``busy_timeout`` of :data:`SQLITE_BUSY_TIMEOUT_S`.
    """
    parsed = normalize_url(url)
    if parsed.get_backend_name() == "postgresql":
        engine_kwargs.setdefault("pool_pre_ping", True)
        return sa.create_engine(parsed, echo=echo, **engine_kwargs)

    memory = _sqlite_is_memory(parsed)
    connect_args = dict(engine_kwargs.pop("connect_args", {}))
    connect_args.setdefault("check_same_thread", False)
    connect_args.setdefault("timeout", SQLITE_BUSY_TIMEOUT_S)
    if memory:
        engine_kwargs.setdefault("poolclass", StaticPool)
    else:
        assert parsed.database is not None
        Path(parsed.database).expanduser().parent.mkdir(parents=True, exist_ok=True)
    engine = sa.create_engine(parsed, echo=echo, connect_args=connect_args, **engine_kwargs)
    _install_sqlite_pragmas(engine, wal=not memory)
    return engine


def _install_sqlite_pragmas(engine: Engine, *, wal: bool) -> None:
    busy_ms = int(SQLITE_BUSY_TIMEOUT_S * 1000)

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_conn: Any, _record: Any) -> None:
        # Let SQLAlchemy, not the driver, decide when transactions begin (see "begin" below).
        dbapi_conn.isolation_level = None
        cur = dbapi_conn.cursor()
        try:
            cur.execute("PRAGMA foreign_keys=ON")
            cur.execute(f"PRAGMA busy_timeout={busy_ms}")
            if wal:
                cur.execute("PRAGMA journal_mode=WAL")
                # Safe with WAL: a crash loses at most the last transactions, never corrupts.
                cur.execute("PRAGMA synchronous=NORMAL")
        finally:
            cur.close()

    @event.listens_for(engine, "begin")
    def _on_begin(conn: sa.Connection) -> None:
        conn.exec_driver_sql("BEGIN IMMEDIATE")


def make_session_factory(engine: Engine) -> sessionmaker[Session]:
    """A session factory bound to ``engine``.

    Sessions keep loaded attributes after commit (``expire_on_commit=False``) so rows can
    be returned from a :func:`session_scope` block and read afterwards.
    """
    return sessionmaker(bind=engine, expire_on_commit=False, autoflush=True)


@contextmanager
def session_scope(factory: sessionmaker[Session]) -> Iterator[Session]:
    """A unit of work: commit when the block ends, roll back if it raises.

    Example:
        >>> with session_scope(factory) as session:
        ...     part = crud.create_part(session, name="hull 7")
    """
    session = factory()
    try:
        yield session
        session.commit()
    except BaseException:
        session.rollback()
        raise
    finally:
        session.close()
