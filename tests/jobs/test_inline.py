"""The inline backend with real worker processes: lifecycle, failures, timeouts, kill -9."""

from __future__ import annotations

import asyncio
import os
import signal
import time
from collections.abc import Iterator
from datetime import timedelta
from pathlib import Path
from typing import Any

import pytest
import sqlalchemy as sa
from sqlalchemy.orm import Session, sessionmaker

from backend.db.models import Job, JobState
from backend.jobs import JobStateConflictError, request_cancel, submit
from backend.jobs.events import Event
from backend.jobs.inline import InlineBackend
from backend.jobs.kinds import load_kinds
from backend.jobs.service import decide_interrupted
from tests.databases import migrated_factory

from .support import collect_events, fast_settings, load, wait_for, wait_state

load_kinds()
FINAL = {"succeeded", "failed", "cancelled"}


@pytest.fixture(scope="module")
def pool(tmp_path_factory: pytest.TempPathFactory) -> Iterator[InlineBackend]:
    """Two worker processes on a SQLite file, shared by this module's tests."""
    root = tmp_path_factory.mktemp("inline")
    url = f"sqlite:///{root / 'jobs.db'}"
    factory = migrated_factory(url)
    backend = InlineBackend(settings=fast_settings(root, url), session_factory=factory)
    backend.start()
    yield backend
    backend.stop()


def _submit(backend: InlineBackend, **kw: Any) -> str:
    timeout_s = kw.pop("timeout_s", None)
    max_attempts = kw.pop("max_attempts", 2)
    with backend.session_factory() as session:
        job = submit(
            session,
            kind="selftest.sleep",
            params=kw,
            timeout_s=timeout_s,
            max_attempts=max_attempts,
        )
    backend.enqueue(job.id)
    return job.id


def _run_and_collect(
    backend: InlineBackend, timeout: float, **params: Any
) -> tuple[str, list[Event]]:
    """Submit a job while subscribed to its events; collect them until the final state."""

    async def main() -> tuple[str, list[Event]]:
        job_id = await asyncio.to_thread(_submit_quiet, backend, params)
        async with backend.events.subscribe(job_id) as sub:
            backend.enqueue(job_id)
            events = await collect_events(sub, timeout, poll=0.5)
        return job_id, events

    return asyncio.run(main())


def _submit_quiet(backend: InlineBackend, params: dict[str, Any]) -> str:
    # Inserted without a wake-up; the subscriber is attached before the workers are woken.
    # (Idle workers also poll, so the job may start a little before enqueue() - that is fine.)
    with backend.session_factory() as session:
        return submit(session, kind="selftest.sleep", params=params).id


def test_job_runs_with_progress_and_result(pool: InlineBackend) -> None:
    job_id, events = _run_and_collect(pool, 30, seconds=1.0, steps=10, telemetry_hz=40)
    job = load(pool.session_factory, job_id)
    assert job.state == JobState.succeeded, job.error
    assert job.attempts == 1 and job.progress == 1.0
    assert job.result is not None and job.result["steps"] == 10 and job.result["attempt"] == 1
    assert job.result["pid"] in pool.worker_pids() and job.result["pid"] != os.getpid()
    assert job.started_at is not None and job.finished_at is not None
    assert (job.finished_at - job.started_at).total_seconds() >= 1.0

    kinds = [e["type"] for e in events]
    assert kinds[-1] == "state" and events[-1]["state"] == "succeeded"
    assert events[-1]["result"]["steps"] == 10
    progress = [e["progress"] for e in events if e["type"] == "progress"]
    assert len(progress) >= 5 and progress == sorted(progress) and progress[-1] == 1.0
    telemetry = [e for e in events if e["type"] == "telemetry"]
    assert len(telemetry) >= 30  # 40 Hz for 1 s, at least 20 Hz delivered
    assert telemetry[0]["topic"] == "selftest.joints" and len(telemetry[0]["data"]["q"]) == 6


def test_failing_job_records_a_readable_error(pool: InlineBackend) -> None:
    job_id = _submit(pool, seconds=0.2, steps=4, fail=True)
    job = wait_state(pool.session_factory, job_id, FINAL, 30)
    assert job.state == JobState.failed
    assert job.error == "SelftestError: selftest.sleep failed on purpose at step 2 of 4"
    assert job.message is not None and "Traceback" in job.message
    assert job.attempts == 1  # a job that raises is not retried


def test_cancel_queued_and_running(pool: InlineBackend) -> None:
    factory = pool.session_factory
    blockers = [_submit(pool, seconds=20, steps=200) for _ in range(2)]
    for b in blockers:
        wait_state(factory, b, {"running"}, 30)
    waiting = _submit(pool, seconds=0.1, steps=1)
    with factory() as session:
        assert request_cancel(session, job_id=waiting).state == JobState.cancelled
        t0 = time.monotonic()
        for b in blockers:
            assert request_cancel(session, job_id=b).state == JobState.running
    for b in blockers:
        job = wait_state(factory, b, FINAL, 10)
        assert job.state == JobState.cancelled and job.result is None
    assert time.monotonic() - t0 < 3.0  # stopped at the next check, not at the end
    job = load(factory, waiting)
    assert job.attempts == 0 and job.started_at is None  # it never ran


def test_time_limit_stops_a_job(pool: InlineBackend) -> None:
    # One 30 s slice: the job never checks in, the alarm interrupts its sleep.
    job_id = _submit(pool, seconds=30, steps=1, timeout_s=0.5)
    job = wait_state(pool.session_factory, job_id, FINAL, 15)
    assert job.state == JobState.failed and job.error == "timed out after 0.5 s"
    assert job.started_at is not None and job.finished_at is not None
    assert (job.finished_at - job.started_at).total_seconds() < 3.0


def test_overdue_worker_is_killed_and_replaced(pool: InlineBackend) -> None:
    # A job whose worker ignores its alarm (stuck in C code) looks like this row: running
    # past limit + grace under a live worker. The supervisor kills that worker.
    factory = pool.session_factory
    slot = pool._slots[0]
    victim = slot.process
    with factory() as session:
        job = submit(session, kind="selftest.sleep", params={}, timeout_s=1.0)
    with factory() as session, session.begin():
        session.execute(
            sa.update(Job)
            .where(Job.id == job.id)
            .values(
                state=JobState.running,
                attempts=1,
                worker_id=slot.worker_id,
                started_at=_ago(60),
                heartbeat_at=_ago(0),
            )
        )
    done = wait_state(factory, job.id, FINAL, 10)
    assert done.state == JobState.failed and done.error is not None
    assert done.error.startswith("timed out after 1 s (the worker did not stop and was killed)")
    wait_for(lambda: not victim.is_alive(), 10, "the overdue worker to die")
    wait_for(
        lambda: len(pool.worker_pids()) == 2 and victim.pid not in pool.worker_pids(),
        15,
        "a replacement",
    )
    # The pool still works.
    again = _submit(pool, seconds=0.1, steps=1)
    assert wait_state(factory, again, FINAL, 30).state == JobState.succeeded


def _ago(seconds: float) -> Any:
    from backend.core.clock import utcnow

    return utcnow() - timedelta(seconds=seconds)


def _pid_of(job: Job) -> int:
    assert job.worker_id is not None
    return int(job.worker_id.split(":")[2])


def test_kill_9_mid_job_is_retried(pool: InlineBackend) -> None:
    factory = pool.session_factory
    job_id = _submit(pool, seconds=3, steps=30)
    running = wait_state(factory, job_id, {"running"}, 30)
    wait_for(lambda: load(factory, job_id).progress > 0, 10, "some progress")
    os.kill(_pid_of(running), signal.SIGKILL)
    t0 = time.monotonic()
    requeued = wait_for(
        lambda: j if (j := load(factory, job_id)).attempts == 2 or j.state != "running" else None,
        10,
        "the job to be re-queued",
    )
    assert time.monotonic() - t0 < pool.settings.heartbeat_timeout_s + 2.0
    done = wait_state(factory, job_id, FINAL, 40)
    assert done.state == JobState.succeeded and done.attempts == 2, (requeued.message, done.error)
    assert done.result is not None and done.result["attempt"] == 2


def test_kill_9_on_the_last_attempt_fails(pool: InlineBackend) -> None:
    factory = pool.session_factory
    job_id = _submit(pool, seconds=5, steps=50, max_attempts=1)
    running = wait_state(factory, job_id, {"running"}, 30)
    os.kill(_pid_of(running), signal.SIGKILL)
    done = wait_state(factory, job_id, FINAL, pool.settings.heartbeat_timeout_s + 5)
    assert done.state == JobState.failed
    assert done.error is not None and "killed by signal 9" in done.error


def _submit_motion(backend: InlineBackend, **params: Any) -> str:
    with backend.session_factory() as session:
        job = submit(session, kind="selftest.motion", params=params, max_attempts=2)
    backend.enqueue(job.id)
    return job.id


@pytest.mark.parametrize("resume", [True, False])
def test_kill_9_of_robot_motion_waits_for_the_operator(pool: InlineBackend, resume: bool) -> None:
    factory = pool.session_factory
    job_id = _submit_motion(pool, seconds=3, steps=30)
    running = wait_state(factory, job_id, {"running"}, 30)
    wait_for(lambda: load(factory, job_id).progress > 0, 10, "some progress")
    os.kill(_pid_of(running), signal.SIGKILL)
    stopped = wait_state(factory, job_id, {"interrupted"}, pool.settings.heartbeat_timeout_s + 5)
    assert (
        stopped.message is not None and "step" in stopped.message and "retract" in stopped.message
    )
    time.sleep(2 * pool.settings.heartbeat_interval_s + 1.0)
    still = load(factory, job_id)
    assert still.state == JobState.interrupted and still.attempts == 1, "it was re-run by itself"
    with factory() as session:
        decided = decide_interrupted(session, job_id=job_id, resume=resume, by="alice")
    if resume:
        pool.enqueue(job_id)
        done = wait_state(factory, job_id, FINAL, 40)
        assert done.state == JobState.succeeded and done.attempts == 2
    else:
        assert decided.state == JobState.failed and "aborted by alice" in (decided.error or "")
    with factory() as session, pytest.raises(JobStateConflictError):
        decide_interrupted(session, job_id=job_id, resume=True, by="alice")


def test_queued_jobs_survive_a_restart(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'jobs.db'}"
    factory: sessionmaker[Session] = migrated_factory(url)
    settings = fast_settings(tmp_path, url, job_workers=1)
    first = InlineBackend(settings=settings, session_factory=factory, stop_wait_s=0.2)
    first.start()
    with factory() as session:
        long_id = submit(session, kind="selftest.sleep", params={"seconds": 2, "steps": 20}).id
        later_id = submit(session, kind="selftest.sleep", params={"seconds": 0, "steps": 1}).id
    first.enqueue(long_id)
    wait_state(factory, long_id, {"running"}, 30)
    first.stop()  # the API goes down mid-job
    interrupted = load(factory, long_id)
    assert interrupted.state == JobState.queued and interrupted.attempts == 0
    assert "shut down" in (interrupted.message or "")
    assert load(factory, later_id).state == JobState.queued

    second = InlineBackend(settings=settings, session_factory=factory)
    second.start()  # nothing is enqueued: the workers find the queued rows themselves
    try:
        for job_id in (long_id, later_id):
            job = wait_state(factory, job_id, FINAL, 40)
            assert job.state == JobState.succeeded and job.attempts == 1
    finally:
        second.stop()
