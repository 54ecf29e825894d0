"""`hullscan db upgrade / current / downgrade`."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from backend.cli.main import app
from backend.db.migrate import current, head


def test_db_commands(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    url = f"sqlite:///{tmp_path / 'cli.db'}"
    runner = CliRunner()

    res = runner.invoke(app, ["db", "current", "--url", url])
    assert res.exit_code == 0, res.output
    assert "never migrated" in res.output

    res = runner.invoke(app, ["db", "upgrade", "--url", url])
    assert res.exit_code == 0, res.output
    assert f"at revision {head()}" in res.output
    assert current(url) == head()
    res = runner.invoke(app, ["db", "current", "--url", url])
    assert "up to date" in res.output

    res = runner.invoke(app, ["db", "downgrade", "base", "--url", url])
    assert res.exit_code == 0, res.output
    assert current(url) is None


def test_db_upgrade_uses_settings_url(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from backend.core.settings import get_settings

    url = f"sqlite:///{tmp_path / 'from_env.db'}"
    monkeypatch.setenv("HULLSCAN_DATABASE_URL", url)
    get_settings.cache_clear()
    try:
        res = CliRunner().invoke(app, ["db", "upgrade"])
    finally:
        get_settings.cache_clear()
    assert res.exit_code == 0, res.output
    assert current(url) == head()


def test_db_upgrade_bad_url() -> None:
    res = CliRunner().invoke(app, ["db", "upgrade", "--url", "mysql://x@y/z"])
    assert res.exit_code == 1
    assert "unsupported database backend" in res.output
