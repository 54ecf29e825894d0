"""State transitions of a job row, each one atomic and fenced.

Every write a worker makes is conditional on the row still being ``running`` under the same
attempt (``attempts`` is the fencing token): once the heartbeat monitor has re-queued or
failed a job, the worker that lost it can no longer overwrite it. Claims are a single
``UPDATE ... WHERE state = 'queued'``, so with any number of processes and either database
exactly one claimer wins each attempt.
"""

from __future__ import annotations

import logging
from datetime import timedelta
from typing import Any, NamedTuple

import sqlalchemy as sa
from sqlalchemy.orm import Session, sessionmaker

from backend.core.clock import as_utc, utcnow
from backend.db import Job, JobState, session_scope

from .registry import moves_robot

log = logging.getLogger(__name__)

CLAIM_RETRIES = 8
"""Candidates tried by :func:`claim_next` before giving up when other claimers keep winning."""


class Claim(NamedTuple):
    """A job this worker owns for one attempt."""

    job_id: str
    kind: str
    params: dict[str, Any]
    attempt: int
    timeout_s: float | None
    worker_id: str


def _fence(job_id: str, attempt: int) -> sa.ColumnElement[bool]:
    return sa.and_(Job.id == job_id, Job.state == JobState.running, Job.attempts == attempt)


def claim(factory: sessionmaker[Session], *, job_id: str, worker_id: str) -> Claim | None:
    """Take ``job_id`` if it is still queued.

    Returns:
        The claim, or ``None`` when the job is not queued (already taken, finished or gone).
    """
    now = utcnow()
    with session_scope(factory) as session:
        res = session.execute(
            sa.update(Job)
            .where(Job.id == job_id, Job.state == JobState.queued)
            .values(
                state=JobState.running,
                attempts=Job.attempts + 1,
                worker_id=worker_id,
                started_at=now,
                heartbeat_at=now,
                finished_at=None,
                progress=0.0,
                error=None,
            )
            .execution_options(synchronize_session=False)
        )
        if res.rowcount != 1:  # type: ignore[attr-defined]
            return None
        row = session.execute(
            sa.select(Job.kind, Job.params, Job.attempts, Job.timeout_s).where(Job.id == job_id)
        ).one()
    return Claim(job_id, row.kind, dict(row.params or {}), row.attempts, row.timeout_s, worker_id)


def claim_next(factory: sessionmaker[Session], *, worker_id: str) -> Claim | None:
    """Claim the oldest queued job, or return ``None`` when none is left."""
    for _ in range(CLAIM_RETRIES):
        with factory() as session:
            ids = list(
                session.scalars(
                    sa.select(Job.id)
                    .where(Job.state == JobState.queued)
                    .order_by(Job.created_at, Job.id)
                    .limit(4)
                )
            )
        if not ids:
            return None
        for job_id in ids:
            got = claim(factory, job_id=job_id, worker_id=worker_id)
            if got is not None:
                return got
    return None


class BeatResult(NamedTuple):
    owned: bool
    cancel_requested: bool


def beat(
    factory: sessionmaker[Session],
    *,
    job_id: str,
    attempt: int,
    progress: tuple[float, str | None, str | None] | None = None,
) -> BeatResult:
    """Refresh the heartbeat (and optionally progress) of an owned job.

    Returns:
        Whether the worker still owns the job and whether a cancel was requested.
    """
    values: dict[str, Any] = {"heartbeat_at": utcnow()}
    if progress is not None:
        values.update(progress=progress[0], stage=progress[1], message=progress[2])
    with session_scope(factory) as session:
        res = session.execute(
            sa.update(Job)
            .where(_fence(job_id, attempt))
            .values(**values)
            .execution_options(synchronize_session=False)
        )
        if res.rowcount != 1:  # type: ignore[attr-defined]
            return BeatResult(False, False)
        flag = session.scalar(sa.select(Job.cancel_requested).where(Job.id == job_id))
    return BeatResult(True, bool(flag))


def poll(factory: sessionmaker[Session], *, job_id: str, attempt: int) -> BeatResult:
    """Read ownership and the cancel flag without writing."""
    with factory() as session:
        row = session.execute(
            sa.select(Job.state, Job.attempts, Job.cancel_requested).where(Job.id == job_id)
        ).one_or_none()
    if row is None or row.state != JobState.running or row.attempts != attempt:
        return BeatResult(False, False)
    return BeatResult(True, bool(row.cancel_requested))


def finish(
    factory: sessionmaker[Session],
    *,
    job_id: str,
    attempt: int,
    state: JobState,
    result: dict[str, Any] | None = None,
    error: str | None = None,
    message: str | None = None,
) -> Job | None:
    """Record the end of an owned attempt.

    Returns:
        The updated row (detached), or ``None`` when the worker no longer owned it.
    """
    values: dict[str, Any] = {
        "state": state,
        "finished_at": utcnow(),
        "error": error,
        "message": message,
    }
    if result is not None:
        # Otherwise the column keeps what the attempt saved (a scan's checkpoint: the data
        # of its completed segments stays named by a failed or cancelled job).
        values["result"] = result
    if state == JobState.succeeded:
        values["progress"] = 1.0
    return _transition(factory, _fence(job_id, attempt), job_id, values)


def save_checkpoint(
    factory: sessionmaker[Session] | None,
    *,
    job_id: str,
    attempt: int,
    checkpoint: dict[str, Any],
    session: Session | None = None,
) -> bool:
    """Store an owned attempt's durable progress as ``result = {"checkpoint": ...}``.

    Args:
        factory: Sessions (used when ``session`` is None).
        job_id: The job.
        attempt: The attempt writing (the fence).
        checkpoint: JSON-able progress of the job.
        session: Commit in this session instead (with what it holds: an artifact row
            the checkpoint names goes in the same transaction).

    Returns:
        Whether the attempt still owned the job (nothing was written otherwise).
    """
    stmt = (
        sa.update(Job)
        .where(_fence(job_id, attempt))
        .values(result={"checkpoint": checkpoint})
        .execution_options(synchronize_session=False)
    )
    if session is None:
        assert factory is not None
        with session_scope(factory) as own:
            res = own.execute(stmt)
            return bool(res.rowcount == 1)  # type: ignore[attr-defined]
    res = session.execute(stmt)
    if res.rowcount != 1:  # type: ignore[attr-defined]
        session.rollback()
        return False
    session.commit()
    return True


def read_checkpoint(factory: sessionmaker[Session], *, job_id: str) -> dict[str, Any] | None:
    """The checkpoint an earlier attempt of ``job_id`` saved, or None."""
    with factory() as session:
        result = session.scalar(sa.select(Job.result).where(Job.id == job_id))
    cp = (result or {}).get("checkpoint") if isinstance(result, dict) else None
    return dict(cp) if isinstance(cp, dict) else None


def _transition(
    factory: sessionmaker[Session],
    where: sa.ColumnElement[bool],
    job_id: str,
    values: dict[str, Any],
) -> Job | None:
    with session_scope(factory) as session:
        res = session.execute(
            sa.update(Job)
            .where(where)
            .values(**values)
            .execution_options(synchronize_session=False)
        )
        if res.rowcount != 1:  # type: ignore[attr-defined]
            return None
        job = session.get(Job, job_id, populate_existing=True)
        assert job is not None
        session.expunge(job)
        return job


def recover(
    factory: sessionmaker[Session], *, job_id: str, attempt: int, reason: str
) -> Job | None:
    """Handle a running attempt whose worker is gone (no heartbeat, process died).

    A job whose cancel was requested becomes ``cancelled``; one that drives the robot becomes
    ``interrupted`` and waits for an operator (:func:`interrupted_values`); one with attempts
    left goes back to ``queued``; otherwise it ``failed`` with ``reason`` as the error.

    Returns:
        The updated row, or ``None`` when the attempt had already ended.
    """
    with factory() as session:
        row = session.execute(
            sa.select(
                Job.kind, Job.attempts, Job.max_attempts, Job.cancel_requested, Job.message
            ).where(_fence(job_id, attempt))
        ).one_or_none()
    if row is None:
        return None
    now = utcnow()
    if row.cancel_requested:
        values: dict[str, Any] = {
            "state": JobState.cancelled,
            "finished_at": now,
            "message": f"cancelled; the worker stopped while cancelling ({reason})",
        }
    elif moves_robot(row.kind):
        values = interrupted_values(reason, row.message)
    elif row.attempts < row.max_attempts:
        values = {
            "state": JobState.queued,
            "worker_id": None,
            "heartbeat_at": None,
            "progress": 0.0,
            "message": f"re-queued after attempt {row.attempts} of {row.max_attempts}: {reason}",
        }
    else:
        values = {
            "state": JobState.failed,
            "finished_at": now,
            "error": reason,
            "message": f"gave up after {row.attempts} attempt(s) of {row.max_attempts}",
        }
    job = _transition(factory, _fence(job_id, attempt), job_id, values)
    if job is not None:
        log.warning("job %s attempt %d: %s -> %s", job_id, attempt, reason, job.state)
    return job


def release(
    factory: sessionmaker[Session], *, job_id: str, attempt: int, reason: str
) -> Job | None:
    """Put an attempt interrupted by an orderly shutdown back in the queue, uncounted; a job
    that drives the robot becomes ``interrupted`` instead (an operator decides)."""
    with factory() as session:
        row = session.execute(
            sa.select(Job.kind, Job.message).where(_fence(job_id, attempt))
        ).one_or_none()
    if row is not None and moves_robot(row.kind):
        return _transition(
            factory, _fence(job_id, attempt), job_id, interrupted_values(reason, row.message)
        )
    values = {
        "state": JobState.queued,
        "attempts": attempt - 1,
        "worker_id": None,
        "heartbeat_at": None,
        "progress": 0.0,
        "message": f"re-queued: {reason}",
    }
    return _transition(factory, _fence(job_id, attempt), job_id, values)


def interrupted_values(reason: str, last_message: str | None) -> dict[str, Any]:
    """The row values of a robot-motion job whose worker stopped: ``interrupted``, with what it
    was doing, until an operator resumes or aborts it."""
    where = f" at {last_message}" if last_message else ""
    return {
        "state": JobState.interrupted,
        "worker_id": None,
        "heartbeat_at": None,
        "message": (
            f"interrupted{where}: {reason}. The robot may have stopped anywhere, even on the "
            "part: resume (it retracts first, then continues from its last completed "
            "segment) or abort (the data recorded so far stays stored)"
        ),
    }


def stale_jobs(
    factory: sessionmaker[Session], *, heartbeat_timeout_s: float
) -> list[tuple[str, int, float]]:
    """Running jobs whose last heartbeat is older than ``heartbeat_timeout_s``.

    Returns:
        ``(job_id, attempt, silence_s)`` for each.
    """
    now = utcnow()
    cutoff = now - timedelta(seconds=heartbeat_timeout_s)
    with factory() as session:
        rows = session.execute(
            sa.select(Job.id, Job.attempts, Job.heartbeat_at, Job.started_at).where(
                Job.state == JobState.running,
                sa.func.coalesce(Job.heartbeat_at, Job.started_at) < cutoff,
            )
        ).all()
    out = []
    for r in rows:
        last = as_utc(r.heartbeat_at or r.started_at) or now
        out.append((r.id, r.attempts, (now - last).total_seconds()))
    return out


def overdue_jobs(
    factory: sessionmaker[Session],
    *,
    default_timeout_s: float,
    grace_s: float,
    worker_ids: set[str] | None = None,
) -> list[tuple[str, int, str | None, float]]:
    """Running jobs past their wall-clock limit plus ``grace_s``.

    Args:
        default_timeout_s: Limit of jobs submitted without one, in [s].
        grace_s: Extra time the worker gets to stop by itself, in [s].
        worker_ids: Only jobs run by these workers (all when ``None``).

    Returns:
        ``(job_id, attempt, worker_id, timeout_s)`` for each.
    """
    now = utcnow()
    q = sa.select(Job.id, Job.attempts, Job.worker_id, Job.timeout_s, Job.started_at).where(
        Job.state == JobState.running
    )
    if worker_ids is not None:
        if not worker_ids:
            return []
        q = q.where(Job.worker_id.in_(sorted(worker_ids)))
    with factory() as session:
        rows = session.execute(q).all()
    out = []
    for r in rows:
        limit = r.timeout_s or default_timeout_s
        started = as_utc(r.started_at) or now
        if (now - started).total_seconds() > limit + grace_s:
            out.append((r.id, r.attempts, r.worker_id, limit))
    return out


def running_for_worker(factory: sessionmaker[Session], *, worker_id: str) -> list[tuple[str, int]]:
    """``(job_id, attempt)`` of the jobs ``worker_id`` is running."""
    with factory() as session:
        rows = session.execute(
            sa.select(Job.id, Job.attempts).where(
                Job.state == JobState.running, Job.worker_id == worker_id
            )
        ).all()
    return [(r.id, r.attempts) for r in rows]


def fail(factory: sessionmaker[Session], *, job_id: str, attempt: int, error: str) -> Job | None:
    """Fail an attempt from outside the worker (timeout enforcement)."""
    values = {"state": JobState.failed, "finished_at": utcnow(), "error": error}
    return _transition(factory, _fence(job_id, attempt), job_id, values)


def queued_ids(factory: sessionmaker[Session]) -> list[str]:
    """Ids of every queued job, oldest first."""
    with factory() as session:
        return list(
            session.scalars(
                sa.select(Job.id).where(Job.state == JobState.queued).order_by(Job.created_at)
            )
        )
