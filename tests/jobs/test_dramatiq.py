"""The dramatiq backend through real Redis with a `hullscan worker` subprocess."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy.orm import Session, sessionmaker

from backend.core.settings import Settings
from backend.db.models import JobState
from backend.jobs import submit
from backend.jobs.dramatiq_backend import DramatiqBackend
from backend.jobs.events import Event
from backend.jobs.kinds import load_kinds
from tests.databases import migrated_factory

from .support import collect_events, fast_settings, load, wait_for, wait_state

pytestmark = pytest.mark.redis
load_kinds()
FINAL = {"succeeded", "failed", "cancelled"}
REPO = Path(__file__).resolve().parents[2]


def _env(settings: Settings, queue: str) -> dict[str, str]:
    env = dict(os.environ)
    env.update(
        HULLSCAN_DATABASE_URL=settings.resolved_database_url,
        HULLSCAN_DATA_DIR=str(settings.data_dir),
        HULLSCAN_BROKER_URL=settings.broker_url,
        HULLSCAN_HEARTBEAT_INTERVAL_S=str(settings.heartbeat_interval_s),
        HULLSCAN_HEARTBEAT_TIMEOUT_S=str(settings.heartbeat_timeout_s),
        HULLSCAN_JOB_QUEUE=queue,
        PYTHONUNBUFFERED="1",
    )
    return env


@pytest.fixture
def cell(
    redis_url: str, tmp_path: Path
) -> Iterator[tuple[DramatiqBackend, sessionmaker[Session], subprocess.Popen[bytes]]]:
    """An API-side backend and a `hullscan worker` (1 process x 2 threads) on a private queue."""
    url = f"sqlite:///{tmp_path / 'jobs.db'}"
    factory = migrated_factory(url)
    settings = fast_settings(tmp_path, url, job_backend="dramatiq", broker_url=redis_url)
    queue = f"test-{uuid.uuid4().hex[:10]}"
    backend = DramatiqBackend(settings=settings, session_factory=factory, queue_name=queue)
    log = open(tmp_path / "worker.log", "wb")  # noqa: SIM115 - closed below
    worker = subprocess.Popen(
        [sys.executable, "-m", "backend.cli.worker", "--processes", "1", "--threads", "2"],
        cwd=REPO,
        env=_env(settings, queue),
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    backend.start()
    try:
        yield backend, factory, worker
    finally:
        backend.stop()
        if worker.poll() is None:
            os.killpg(worker.pid, signal.SIGTERM)
            try:
                worker.wait(20)
            except subprocess.TimeoutExpired:
                os.killpg(worker.pid, signal.SIGKILL)
                worker.wait(5)
        log.close()
        backend.broker.client.delete(f"dramatiq:{queue}", f"dramatiq:{queue}.msgs")


def _submit(backend: DramatiqBackend, factory: sessionmaker[Session], **params: object) -> str:
    with factory() as session:
        job_id = submit(session, kind="selftest.sleep", params=params, max_attempts=2).id
    backend.enqueue(job_id)
    return job_id


def test_jobs_run_on_the_worker_with_events(cell: tuple) -> None:
    backend, factory, _worker = cell

    async def follow() -> tuple[str, list[Event]]:
        with factory() as session:
            job_id = submit(session, kind="selftest.sleep", params={"seconds": 1, "steps": 5}).id
        async with backend.events.subscribe(job_id) as sub:
            backend.enqueue(job_id)
            backend.enqueue(job_id)  # a duplicate (redelivered) message must not run it twice
            events = await collect_events(sub, 60, poll=1.0)
        return job_id, events

    job_id, events = asyncio.run(follow())
    job = load(factory, job_id)
    assert job.state == JobState.succeeded and job.attempts == 1, job.error
    assert job.worker_id is not None and job.worker_id.startswith("dramatiq:")
    assert job.result is not None and job.result["pid"] != os.getpid()
    progress = [e["progress"] for e in events if e["type"] == "progress"]
    assert progress and progress == sorted(progress) and progress[-1] == 1.0
    assert events[-1]["state"] == "succeeded"

    failing = _submit(backend, factory, seconds=0.1, steps=2, fail=True)
    done = wait_state(factory, failing, FINAL, 30)
    assert done.state == JobState.failed and done.error is not None
    assert done.error.startswith("SelftestError: selftest.sleep failed on purpose")

    limited_id = None
    with factory() as session:
        limited_id = submit(
            session, kind="selftest.sleep", params={"seconds": 20, "steps": 200}, timeout_s=0.5
        ).id
    backend.enqueue(limited_id)
    done = wait_state(factory, limited_id, FINAL, 30)
    assert done.state == JobState.failed and done.error == "timed out after 0.5 s"


def test_kill_9_of_a_worker_process_is_recovered(cell: tuple) -> None:
    backend, factory, _worker = cell
    job_id = _submit(backend, factory, seconds=4, steps=40)
    running = wait_state(factory, job_id, {"running"}, 60)
    assert running.worker_id is not None
    pid = int(running.worker_id.split(":")[2])
    os.kill(pid, signal.SIGKILL)
    t0 = time.monotonic()
    wait_for(
        lambda: (j := load(factory, job_id)).state != JobState.running or j.attempts > 1,
        backend.settings.heartbeat_timeout_s + 3.0,
        "the heartbeat monitor to re-queue the job",
    )
    detected = time.monotonic() - t0
    done = wait_state(factory, job_id, FINAL, 60)
    assert done.state == JobState.succeeded and done.attempts == 2, done.error
    assert done.worker_id is not None and int(done.worker_id.split(":")[2]) != pid
    assert detected <= backend.settings.heartbeat_timeout_s + 3.0
