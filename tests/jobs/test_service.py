"""Service functions, claiming, fencing and the heartbeat monitor on SQLite and PostgreSQL."""

from __future__ import annotations

import threading
from datetime import timedelta
from pathlib import Path
from typing import Any

import pytest
import sqlalchemy as sa
from pydantic import BaseModel
from sqlalchemy.orm import Session, sessionmaker

from backend.core.clock import utcnow
from backend.core.errors import InvalidInputError
from backend.db.crud.parts import create_part
from backend.db.models import Job, JobState
from backend.jobs import (
    InvalidJobParamsError,
    JobCancelled,
    JobContext,
    JobError,
    JobNotFoundError,
    JobStateConflictError,
    UnknownJobKindError,
    get_kind,
    job_kind,
    lifecycle,
    list_jobs,
    request_cancel,
    submit,
)
from backend.jobs.events import Event
from backend.jobs.kinds import load_kinds
from backend.jobs.monitor import HeartbeatMonitor
from backend.storage import ArtifactStore

from .support import fast_settings, load

load_kinds()


def _submit(factory: sessionmaker[Session], **params: Any) -> str:
    with factory() as session:
        job = submit(session, kind="selftest.sleep", params=params, max_attempts=2)
        return job.id


def _age(factory: sessionmaker[Session], job_id: str, seconds: float, column: str) -> None:
    with factory() as session, session.begin():
        session.execute(
            sa.update(Job)
            .where(Job.id == job_id)
            .values({column: utcnow() - timedelta(seconds=seconds)})
        )


class _Sink:
    def __init__(self) -> None:
        self.events: list[Event] = []

    def publish(self, event: Event) -> None:
        self.events.append(event)


def _part(factory: sessionmaker[Session]) -> str:
    with factory() as session:
        part_id = create_part(session, name="hull 7").id
        session.commit()
        return part_id


def test_submit_validates_and_fills_defaults(factory: sessionmaker[Session]) -> None:
    part_id = _part(factory)
    with factory() as session:
        job = submit(session, kind="selftest.sleep", params={"seconds": 0.5}, part_id=part_id)
        assert job.state == JobState.queued
        assert job.params == {"seconds": 0.5, "steps": 10, "fail": False, "telemetry_hz": 0.0}
        assert job.attempts == 0 and job.part_id == part_id and job.timeout_s is None
        with pytest.raises(InvalidInputError, match="does not exist") as ei0:
            submit(session, kind="selftest.sleep", params={}, part_id="f" * 32)
        assert ei0.value.field == "part_id"

        with pytest.raises(UnknownJobKindError, match=r"valid kinds: .*selftest\.sleep") as ei:
            submit(session, kind="selftest.nap", params={})
        assert ei.value.field == "kind"

        with pytest.raises(InvalidJobParamsError) as ei2:
            submit(session, kind="selftest.sleep", params={"seconds": -1, "steps": "many"})
        assert ei2.value.field == "params.seconds"
        assert "params.steps" in ei2.value.message

        with pytest.raises(InvalidJobParamsError) as ei3:
            submit(session, kind="selftest.sleep", params={"secnds": 1})
        assert ei3.value.field == "params.secnds"

        with pytest.raises(InvalidInputError) as ei4:
            submit(session, kind="selftest.sleep", params={}, timeout_s=0)
        assert ei4.value.field == "timeout_s"
        count = session.scalar(sa.select(sa.func.count()).select_from(Job))
    assert count == 1


def test_list_filters_counts_and_pages(factory: sessionmaker[Session]) -> None:
    ids = [_submit(factory, seconds=i) for i in range(5)]
    part_id = _part(factory)
    with factory() as session:
        submit(session, kind="selftest.sleep", params={}, part_id=part_id)
    claimed = lifecycle.claim(factory, job_id=ids[0], worker_id="w")
    assert claimed is not None
    with factory() as session:
        items, count = list_jobs(session, limit=3)
        assert count == 6 and len(items) == 3
        assert [j.created_at for j in items] == sorted((j.created_at for j in items), reverse=True)
        page2, _ = list_jobs(session, limit=3, offset=3)
        assert {j.id for j in items}.isdisjoint({j.id for j in page2})
        assert len(page2) == 3
        running, n_running = list_jobs(session, state="running")
        assert n_running == 1 and running[0].id == ids[0]
        _, n_both = list_jobs(session, state=["running", JobState.queued])
        assert n_both == 6
        part, n_part = list_jobs(session, part_id=part_id)
        assert n_part == 1 and part[0].part_id == part_id
        assert list_jobs(session, kind="plan")[1] == 0
        with pytest.raises(InvalidInputError, match="valid states") as ei:
            list_jobs(session, state="sleeping")
        assert ei.value.field == "state"
        with pytest.raises(InvalidInputError):
            list_jobs(session, limit=0)


def test_cancel_transitions(factory: sessionmaker[Session]) -> None:
    queued, running = _submit(factory), _submit(factory)
    claim = lifecycle.claim(factory, job_id=running, worker_id="w")
    assert claim is not None
    with factory() as session:
        job = request_cancel(session, job_id=queued)
        assert job.state == JobState.cancelled and job.finished_at is not None
        job = request_cancel(session, job_id=running)
        assert job.state == JobState.running and job.cancel_requested
        with pytest.raises(JobStateConflictError, match="already cancelled"):
            request_cancel(session, job_id=queued)
        with pytest.raises(JobNotFoundError):
            request_cancel(session, job_id="0" * 32)
    # A cancelled queued job can never be claimed.
    assert lifecycle.claim(factory, job_id=queued, worker_id="w") is None
    assert lifecycle.poll(factory, job_id=running, attempt=1).cancel_requested


def test_claims_are_exclusive_under_concurrency(factory: sessionmaker[Session]) -> None:
    ids = {_submit(factory) for _ in range(24)}
    claimed: list[str] = []
    lock = threading.Lock()
    barrier = threading.Barrier(6)

    def worker(n: int) -> None:
        barrier.wait()
        while (c := lifecycle.claim_next(factory, worker_id=f"w{n}")) is not None:
            with lock:
                claimed.append(c.job_id)

    threads = [threading.Thread(target=worker, args=(n,)) for n in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert sorted(claimed) == sorted(ids)  # every job once, none twice
    with factory() as session:
        attempts = session.scalars(sa.select(Job.attempts)).all()
    assert set(attempts) == {1}


def test_fencing_drops_a_stale_workers_writes(factory: sessionmaker[Session]) -> None:
    job_id = _submit(factory)
    first = lifecycle.claim(factory, job_id=job_id, worker_id="old")
    assert first is not None and first.attempt == 1
    assert lifecycle.recover(factory, job_id=job_id, attempt=1, reason="test") is not None
    second = lifecycle.claim(factory, job_id=job_id, worker_id="new")
    assert second is not None and second.attempt == 2
    assert not lifecycle.beat(factory, job_id=job_id, attempt=1).owned
    assert lifecycle.finish(factory, job_id=job_id, attempt=1, state=JobState.succeeded) is None
    done = lifecycle.finish(
        factory, job_id=job_id, attempt=2, state=JobState.succeeded, result={"ok": 1}
    )
    assert done is not None and done.result == {"ok": 1} and done.worker_id == "new"


def test_monitor_requeues_then_fails_silent_jobs(
    factory: sessionmaker[Session], tmp_path: Path
) -> None:
    settings = fast_settings(tmp_path, "sqlite://")
    sink, requeued = _Sink(), []
    monitor = HeartbeatMonitor(
        settings=settings,
        session_factory=factory,
        events=sink,
        on_requeue=requeued.append,
        enforce_timeouts=True,
    )
    job_id = _submit(factory)
    assert lifecycle.claim(factory, job_id=job_id, worker_id="w1") is not None
    assert monitor.sweep() == []  # fresh heartbeat: left alone
    _age(factory, job_id, 5.0, "heartbeat_at")
    [changed] = monitor.sweep()
    assert changed.state == JobState.queued and requeued == [job_id]
    assert "re-queued after attempt 1 of 2" in (changed.message or "")

    assert lifecycle.claim(factory, job_id=job_id, worker_id="w2") is not None
    _age(factory, job_id, 5.0, "heartbeat_at")
    [changed] = monitor.sweep()
    assert changed.state == JobState.failed
    assert changed.error == "worker stopped responding (no heartbeat for 1.5 s)"
    assert [e["state"] for e in sink.events] == ["queued", "failed"]

    # A silent job whose cancel was requested ends cancelled, not retried.
    other = _submit(factory)
    assert lifecycle.claim(factory, job_id=other, worker_id="w3") is not None
    with factory() as session:
        request_cancel(session, job_id=other)
    _age(factory, other, 5.0, "heartbeat_at")
    [changed] = monitor.sweep()
    assert changed.state == JobState.cancelled

    # Past its limit plus grace with a live heartbeat: failed as timed out.
    late = _submit(factory)
    with factory() as session, session.begin():
        session.execute(sa.update(Job).where(Job.id == late).values(timeout_s=1.0))
    assert lifecycle.claim(factory, job_id=late, worker_id="w4") is not None
    _age(factory, late, 30.0, "started_at")
    [changed] = monitor.sweep()
    assert changed.state == JobState.failed and changed.error == "timed out after 1 s"


def test_context_reports_progress_and_sees_cancel(
    factory: sessionmaker[Session], tmp_path: Path
) -> None:
    job_id = _submit(factory)
    claim = lifecycle.claim(factory, job_id=job_id, worker_id="w")
    assert claim is not None
    sink = _Sink()
    ctx = JobContext(
        job_id=job_id,
        attempt=1,
        settings=fast_settings(tmp_path, "sqlite://"),
        session_factory=factory,
        store=ArtifactStore(tmp_path / "artifacts"),
        events=sink,
        timeout_s=60.0,
    )
    for i in range(200):  # a tight loop: rate limiting keeps events and writes few
        ctx.report(i / 199, stage="loop")
    progress = [e for e in sink.events if e["type"] == "progress"]
    assert 2 <= len(progress) < 20
    assert progress[-1]["progress"] == 1.0  # the final report always goes out
    assert load(factory, job_id).progress == pytest.approx(1.0)
    ctx.report(0.5, stage="next", message="half")
    row = load(factory, job_id)
    assert (row.progress, row.stage, row.message) == (0.5, "next", "half")
    with pytest.raises(JobError, match="finite"):
        ctx.report(float("nan"))
    ctx.check_cancelled()
    with factory() as session:
        request_cancel(session, job_id=job_id)
    ctx._last_poll = 0.0  # skip the poll rate limit instead of sleeping
    with pytest.raises(JobCancelled):
        ctx.check_cancelled()
    ctx.publish("robot.joints", {"q": [0.0] * 6})
    assert sink.events[-1] == {**sink.events[-1], "type": "telemetry", "topic": "robot.joints"}


class _Params(BaseModel):
    n: int = 1


def test_registry_rejects_conflicting_names() -> None:
    @job_kind("test.echo", params=_Params)
    def echo(ctx: JobContext, params: _Params) -> dict[str, Any]:
        """Echo n.

        More text."""
        return {"n": params.n}

    kind = get_kind("test.echo")
    assert kind.description == "Echo n."
    assert kind.params_schema()["properties"]["n"]["default"] == 1
    with pytest.raises(JobError, match="already registered"):

        @job_kind("test.echo", params=_Params)
        def other(ctx: JobContext, params: _Params) -> dict[str, Any]:
            return {}

    with pytest.raises(JobError, match="pydantic model"):
        job_kind("test.bad", params=dict)  # type: ignore[type-var]
