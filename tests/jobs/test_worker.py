"""Worker processes open the same artifact store as the API: same root, same size limit."""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
from pathlib import Path
from typing import Any

import pytest

from backend.core.settings import Settings
from backend.jobs import inline, lifecycle, submit
from backend.jobs.registry import get_kind
from backend.jobs.worker import worker_services
from backend.storage import ArtifactStore, ArtifactTooLargeError
from tests.databases import migrated_factory

from .support import fast_settings

LIMIT = 4096


def test_worker_store_has_the_configured_size_limit(tmp_path: Path) -> None:
    """Regression: worker stores were opened without ``max_bytes`` and accepted any size."""
    settings = Settings(data_dir=tmp_path, max_upload_bytes=LIMIT)
    with worker_services(settings) as services:
        store = services.store
        assert store.max_bytes == LIMIT == ArtifactStore.from_settings(settings).max_bytes
        assert store.root == settings.resolved_artifact_dir
        assert store.put_bytes(b"x" * LIMIT).size_bytes == LIMIT
        with pytest.raises(ArtifactTooLargeError):
            store.put_bytes(b"x" * (LIMIT + 1))
        assert get_kind("selftest.sleep").name == "selftest.sleep"  # the kinds are loaded


def test_inline_worker_runs_jobs_with_the_limited_store(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The inline worker's main loop hands jobs the store of :func:`worker_services`."""
    url = f"sqlite:///{tmp_path / 'jobs.db'}"
    factory = migrated_factory(url)
    settings = fast_settings(tmp_path, url, max_upload_bytes=LIMIT)
    with factory() as session:
        job_id = submit(session, kind="selftest.sleep", params={"seconds": 0, "steps": 1}).id
    wake_r, wake_w = mp.Pipe(duplex=False)
    events_r, events_w = mp.Pipe(duplex=False)
    seen: dict[str, Any] = {}

    def run_claimed(claim: lifecycle.Claim, *, store: ArtifactStore, **_: Any) -> None:
        seen.update(job_id=claim.job_id, store=store)
        os.write(wake_w.fileno(), b"q")  # one job is enough: tell the worker to quit

    monkeypatch.setattr(inline, "run_claimed", run_claimed)
    os.write(wake_w.fileno(), b"w")
    sigint = signal.getsignal(signal.SIGINT)
    try:
        inline._worker_main(settings, url, events_w, wake_r, os.getppid())
    finally:
        signal.signal(signal.SIGINT, sigint)
        for conn in (wake_r, wake_w, events_r, events_w):
            conn.close()
        factory.kw["bind"].dispose()
    assert seen["job_id"] == job_id
    assert seen["store"].max_bytes == LIMIT
    assert seen["store"].root == settings.resolved_artifact_dir
