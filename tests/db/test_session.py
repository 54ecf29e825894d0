"""Engine settings, URL handling, session_scope and concurrent SQLite writers."""

from __future__ import annotations

import multiprocessing as mp
from datetime import UTC, datetime, timedelta, timezone
from pathlib import Path

import pytest
import sqlalchemy as sa
from sqlalchemy.orm import Session, sessionmaker

from backend.db.errors import DbError
from backend.db.migrate import upgrade
from backend.db.models import Job, Part
from backend.db.session import (
    is_sqlite,
    make_engine,
    make_session_factory,
    normalize_url,
    session_scope,
)


@pytest.mark.parametrize(
    ("given", "expected"),
    [
        ("postgresql://u:p@h:5433/db", "postgresql+psycopg://u:p@h:5433/db"),
        ("postgres://u@h/db", "postgresql+psycopg://u@h/db"),
        ("postgresql+psycopg2://u@h/db", "postgresql+psycopg://u@h/db"),
        ("postgresql+psycopg://u@h/db?options=-csearch_path%3Ds", None),
        ("sqlite:///data/x.db", None),
        ("sqlite://", None),
    ],
)
def test_normalize_url(given: str, expected: str | None) -> None:
    assert normalize_url(given).render_as_string(hide_password=False) == (expected or given)


def test_unsupported_url() -> None:
    with pytest.raises(DbError, match="unsupported database backend 'mysql'"):
        make_engine("mysql://u@h/db")
    with pytest.raises(DbError, match="invalid database URL"):
        make_engine("not a url")


def test_sqlite_pragmas(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'nested' / 'dir' / 'x.db'}"  # parent created
    assert is_sqlite(url)
    engine = make_engine(url)
    with engine.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        assert conn.exec_driver_sql("PRAGMA busy_timeout").scalar() == 30000
    engine.dispose()
    memory = make_engine("sqlite://")
    with memory.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
    memory.dispose()


def test_postgres_engine_uses_psycopg3(postgres_url: str) -> None:
    engine = make_engine(postgres_url.replace("postgresql+psycopg://", "postgresql://"))
    assert engine.dialect.driver == "psycopg"
    with engine.connect() as conn:
        assert conn.execute(sa.text("select 1")).scalar() == 1
    engine.dispose()


@pytest.fixture
def sqlite_factory(tmp_path: Path) -> sessionmaker[Session]:
    url = f"sqlite:///{tmp_path / 'x.db'}"
    upgrade(url)
    return make_session_factory(make_engine(url))


def test_session_scope_commits_and_rolls_back(sqlite_factory: sessionmaker[Session]) -> None:
    with session_scope(sqlite_factory) as s:
        s.add(Part(name="kept"))
    with pytest.raises(RuntimeError), session_scope(sqlite_factory) as s:
        s.add(Part(name="dropped"))
        s.flush()
        raise RuntimeError("abort the unit of work")
    with session_scope(sqlite_factory) as s:
        assert s.scalars(sa.select(Part.name)).all() == ["kept"]


def test_foreign_keys_enforced(sqlite_factory: sessionmaker[Session]) -> None:
    from backend.db.models import QrMarker

    with pytest.raises(sa.exc.IntegrityError), session_scope(sqlite_factory) as s:
        s.add(QrMarker(part_id="0" * 32, payload="orphan"))


def test_timestamps_come_back_aware_utc(db: Session) -> None:
    """SQLite has no time zones; both the models' type and the job table return UTC-aware."""
    local = timezone(timedelta(hours=2))
    part = Part(name="p", created_at=datetime(2025, 1, 1, 12, 0, tzinfo=local))
    job = Job(kind="plan", heartbeat_at=datetime(2025, 1, 1, 9, 30, tzinfo=UTC))
    db.add_all([part, job])
    db.commit()
    db.expunge_all()
    part2 = db.get(Part, part.id)
    job2 = db.get(Job, job.id)
    assert part2 is not None and job2 is not None
    assert part2.created_at == datetime(2025, 1, 1, 10, 0, tzinfo=UTC)
    assert part2.created_at.utcoffset() == timedelta(0)
    assert job2.heartbeat_at == datetime(2025, 1, 1, 9, 30, tzinfo=UTC)
    assert job2.created_at.tzinfo is not None
    # Expired attributes (after commit with the default factory) reload aware as well.
    db.expire(job2)
    assert job2.heartbeat_at is not None and job2.heartbeat_at.tzinfo is not None


def _writer(url: str, n: int, tag: str) -> None:
    engine = make_engine(url)
    factory = make_session_factory(engine)
    for i in range(n):
        # Read, then write, in one transaction: the pattern that fails with deferred BEGIN.
        with session_scope(factory) as s:
            count = s.scalar(sa.select(sa.func.count()).select_from(Part))
            s.add(Part(name=f"{tag}-{i}", description=str(count)))
    engine.dispose()


def test_several_processes_can_write(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'shared.db'}"
    upgrade(url)
    ctx = mp.get_context("spawn")
    procs = [ctx.Process(target=_writer, args=(url, 40, f"w{k}")) for k in range(3)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(120)
    assert [p.exitcode for p in procs] == [0, 0, 0]
    engine = make_engine(url)
    with engine.connect() as conn:
        assert conn.execute(sa.select(sa.func.count()).select_from(Part)).scalar() == 120
    engine.dispose()
