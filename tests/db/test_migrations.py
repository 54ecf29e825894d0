"""Alembic owns the schema: head matches the models, and base ↔ head round-trips."""

from __future__ import annotations

from pathlib import Path

import pytest
import sqlalchemy as sa
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext

from backend.db.migrate import current, downgrade, head, is_up_to_date, upgrade
from backend.db.models import Base
from backend.db.session import make_engine

TABLES = {
    "artifacts",
    "parts",
    "qr_markers",
    "inspection_sessions",
    "stations",
    "captures",
    "plans",
    "scans",
    "cscans",
    "stitch_results",
    "twins",
    "jobs",
}


def _diff(url: str, metadata: sa.MetaData) -> list[object]:
    engine = make_engine(url)
    try:
        with engine.connect() as conn:
            ctx = MigrationContext.configure(conn, opts={"compare_type": True})
            return list(compare_metadata(ctx, metadata))
    finally:
        engine.dispose()


def _tables(url: str) -> set[str]:
    engine = make_engine(url)
    try:
        return set(sa.inspect(engine).get_table_names())
    finally:
        engine.dispose()


def test_head_matches_models(db_url: str) -> None:
    assert current(db_url) is None
    upgrade(db_url)
    assert current(db_url) == head()
    assert is_up_to_date(db_url)
    assert _tables(db_url) == TABLES | {"alembic_version"}
    assert _diff(db_url, Base.metadata) == []


def test_comparison_detects_drift(db_url: str) -> None:
    """The no-diff check above can fail: a model change the migrations lack shows up."""
    upgrade(db_url)
    drifted = sa.MetaData(naming_convention=Base.metadata.naming_convention)
    for table in Base.metadata.tables.values():
        table.to_metadata(drifted)
    drifted.tables["parts"].append_column(sa.Column("colour", sa.String(16)))
    diff = _diff(db_url, drifted)
    assert any(d[0] == "add_column" and d[3].name == "colour" for d in diff)  # type: ignore[index]


def test_downgrade_to_base_and_back(db_url: str) -> None:
    upgrade(db_url)
    downgrade(db_url, "base")
    assert current(db_url) is None
    assert _tables(db_url) <= {"alembic_version"}
    upgrade(db_url)
    assert current(db_url) == head()
    assert _diff(db_url, Base.metadata) == []


def test_upgrade_from_another_cwd(
    db_url: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)  # no alembic.ini or migrations/ here
    upgrade(db_url)
    assert current(db_url) == head()
