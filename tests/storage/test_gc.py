"""Removing files no row references: the store's side (``remove_unreferenced``, ``discard``)
and ``hullscan artifacts gc`` against a migrated database (SQLite and PostgreSQL)."""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from typer.testing import CliRunner

from backend.cli.main import app as cli
from backend.core.settings import get_settings
from backend.db import crud
from backend.storage import ArtifactStore, remove_unreferenced
from tests.databases import migrated_factory

HOUR = 3600.0


def _age(store: ArtifactStore, digest: str, seconds: float) -> None:
    """Make the stored file of ``digest`` look ``seconds`` old."""
    then = time.time() - seconds
    os.utime(store.path(digest), (then, then))


def test_only_old_files_without_a_row_are_removed(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path / "a")
    kept = store.put_bytes(b"referenced").digest
    orphan = store.put_bytes(b"orphan").digest
    young = store.put_bytes(b"young orphan").digest
    for digest in (kept, orphan):
        _age(store, digest, 2 * HOUR)
    asked: list[list[str]] = []

    def referenced(digests: list[str]) -> set[str]:
        asked.append(sorted(digests))
        return {kept} & set(digests)

    dry = remove_unreferenced(store, referenced, older_than_s=HOUR, dry_run=True)
    assert dry.removed == [orphan] and dry.kept_recent == 1 and dry.scanned == 3
    assert store.exists(orphan)
    report = remove_unreferenced(store, referenced, older_than_s=HOUR)
    assert report.removed == [orphan]
    assert store.exists(kept) and store.exists(young) and not store.exists(orphan)
    assert asked[-1] == sorted([kept, orphan, young])
    assert list((store.root / ".tmp").iterdir()) == []  # the moved-aside file is gone too
    with pytest.raises(ValueError, match="older_than_s"):
        remove_unreferenced(store, referenced, older_than_s=-1)


def test_a_file_written_again_is_not_old_and_a_discarded_one_is_stored_anew(
    tmp_path: Path,
) -> None:
    store = ArtifactStore(tmp_path / "a")
    digest = store.put_bytes(b"same bytes").digest
    _age(store, digest, 2 * HOUR)
    store.put_bytes(b"same bytes")  # a writer stores the same bytes: the file is new again
    assert not store.discard(digest, written_before=time.time() - HOUR)
    assert store.exists(digest)
    _age(store, digest, 2 * HOUR)
    assert store.discard(digest, written_before=time.time() - HOUR)
    assert not store.exists(digest)
    assert store.put_bytes(b"same bytes").digest == digest  # stored again, not assumed there
    assert store.read_bytes(digest) == b"same bytes"


@pytest.fixture
def env(db_url: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[str]:
    monkeypatch.setenv("HULLSCAN_DATA_DIR", str(tmp_path))
    monkeypatch.setenv("HULLSCAN_DATABASE_URL", db_url)
    get_settings.cache_clear()
    try:
        yield db_url
    finally:
        get_settings.cache_clear()


def test_cli_gc_removes_old_files_without_an_artifact_row(env: str) -> None:
    factory = migrated_factory(env)
    store = ArtifactStore.from_settings(get_settings())
    info = store.put_bytes(b"a registered artifact")
    with factory() as s:
        crud.register_artifact(s, info=info, media_type="text/plain")
        s.commit()
    factory.kw["bind"].dispose()
    orphan = store.put_bytes(b"left by a failed upload").digest
    young = store.put_bytes(b"an upload still under way").digest
    for digest in (info.digest, orphan):
        _age(store, digest, 3 * HOUR)
    runner = CliRunner()
    dry = runner.invoke(cli, ["artifacts", "gc", "--older-than", "2h", "--dry-run"])
    assert dry.exit_code == 0, dry.output
    assert f"would remove {orphan}" in dry.output and store.exists(orphan)
    done = runner.invoke(cli, ["artifacts", "gc", "--older-than", "2h"])
    assert done.exit_code == 0, done.output
    assert f"removed {orphan}" in done.output
    assert "3 files scanned, removed 1 without a row, kept 1 younger than 2h" in done.output
    assert not store.exists(orphan) and store.exists(info.digest) and store.exists(young)
    bad = runner.invoke(cli, ["artifacts", "gc", "--older-than", "soon"])
    assert bad.exit_code == 2 and "not a duration" in bad.output
