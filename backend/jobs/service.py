"""Keyword-only CRUD for jobs: submit, read, list, cancel (what routes and the CLI call)."""

from __future__ import annotations

import math
from typing import Any

import sqlalchemy as sa
from pydantic import ValidationError
from sqlalchemy.orm import Session

from backend.core.clock import utcnow
from backend.core.errors import InvalidInputError
from backend.core.settings import Settings, get_settings
from backend.db import Job, JobState, Part

from .errors import InvalidJobParamsError, JobNotFoundError, JobStateConflictError
from .registry import get_kind

MAX_LIST_LIMIT = 1000


def validate_params(kind: str, params: dict[str, Any] | None) -> dict[str, Any]:
    """Validate ``params`` against ``kind``'s model and return them with defaults filled in.

    Raises:
        UnknownJobKindError: ``kind`` is not registered (``field="kind"``).
        InvalidJobParamsError: The params do not validate; ``field`` is the first bad path
            (``params.seconds``) and the message lists every problem.
    """
    model = get_kind(kind).params
    try:
        return model.model_validate(params or {}).model_dump(mode="json")
    except ValidationError as exc:
        problems = []
        for err in exc.errors():
            path = ".".join(["params", *(str(p) for p in err.get("loc", ()))])
            problems.append((path, err.get("msg", "invalid")))
        text = "; ".join(f"{p}: {m}" for p, m in problems)
        raise InvalidJobParamsError(
            f"invalid params for job kind {kind!r}: {text}", field=problems[0][0]
        ) from None


def submit(
    session: Session,
    *,
    kind: str,
    params: dict[str, Any] | None,
    part_id: str | None = None,
    timeout_s: float | None = None,
    max_attempts: int | None = None,
    settings: Settings | None = None,
    created_by: str | None = None,
) -> Job:
    """Validate and insert a job in state ``queued`` (committed).

    The caller hands the id to a backend (``JobBackend.enqueue``) afterwards.

    Args:
        session: Database session.
        kind: Registered job kind.
        params: Params for the kind's model.
        part_id: Part the job concerns, if any.
        timeout_s: Wall-clock limit in [s]; ``settings.job_timeout_s`` when omitted.
        max_attempts: Attempts when workers die; ``settings.job_max_attempts`` when omitted.
        settings: The service's settings (defaults read from the environment when omitted).
        created_by: The user submitting it, recorded on the row.

    Raises:
        UnknownJobKindError, InvalidJobParamsError, InvalidInputError: Bad input (HTTP 422).
    """
    clean = validate_params(kind, params)
    if timeout_s is not None and not (math.isfinite(timeout_s) and timeout_s > 0):
        raise InvalidInputError(
            f"timeout_s must be a positive number of seconds, got {timeout_s}", field="timeout_s"
        )
    if part_id is not None and session.get(Part, part_id) is None:
        raise InvalidInputError(f"part {part_id!r} does not exist", field="part_id")
    settings = settings or get_settings()
    attempts = settings.job_max_attempts if max_attempts is None else max_attempts
    if attempts < 1:
        raise InvalidInputError(f"max_attempts must be >= 1, got {attempts}", field="max_attempts")
    job = Job(
        kind=kind,
        params=clean,
        state=JobState.queued,
        part_id=part_id,
        timeout_s=timeout_s,
        max_attempts=attempts,
        created_at=utcnow(),
        created_by=created_by,
    )
    session.add(job)
    session.commit()
    return job


def get_job(session: Session, *, job_id: str) -> Job:
    """The job ``job_id``.

    Raises:
        JobNotFoundError: No such job.
    """
    job = session.get(Job, job_id, populate_existing=True)
    if job is None:
        raise JobNotFoundError(f"job {job_id!r} does not exist", field="job_id")
    return job


def _coerce_state(state: JobState | str) -> JobState:
    try:
        return JobState(state)
    except ValueError:
        valid = ", ".join(s.value for s in JobState)
        raise InvalidInputError(
            f"unknown job state {state!r}; valid states: {valid}", field="state"
        ) from None


def list_jobs(
    session: Session,
    *,
    state: JobState | str | list[JobState | str] | None = None,
    kind: str | None = None,
    part_id: str | None = None,
    limit: int = 100,
    offset: int = 0,
) -> tuple[list[Job], int]:
    """Jobs matching every given filter, newest first.

    Args:
        state: One state or several.
        kind: Job kind.
        part_id: Part id.
        limit: Page size, 1-1000.
        offset: Rows to skip.

    Returns:
        ``(page, count)`` where ``count`` counts every match, not just the page.
    """
    if not 1 <= limit <= MAX_LIST_LIMIT:
        raise InvalidInputError(
            f"limit must be in [1, {MAX_LIST_LIMIT}], got {limit}", field="limit"
        )
    if offset < 0:
        raise InvalidInputError(f"offset must be >= 0, got {offset}", field="offset")
    conds: list[sa.ColumnElement[bool]] = []
    if state is not None:
        states = state if isinstance(state, list) else [state]
        conds.append(Job.state.in_([_coerce_state(s) for s in states]))
    if kind is not None:
        conds.append(Job.kind == kind)
    if part_id is not None:
        conds.append(Job.part_id == part_id)
    count = session.scalar(sa.select(sa.func.count()).select_from(Job).where(*conds)) or 0
    items = list(
        session.scalars(
            sa.select(Job)
            .where(*conds)
            .order_by(Job.created_at.desc(), Job.id.desc())
            .limit(limit)
            .offset(offset)
        )
    )
    return items, int(count)


def request_cancel(session: Session, *, job_id: str, by: str | None = None) -> Job:
    """Cancel a job (``by``: the user asking, recorded on the row).

    A queued job becomes ``cancelled`` at once; a running one gets ``cancel_requested`` and its
    worker stops at the next ``check_cancelled``.

    Raises:
        JobNotFoundError: No such job.
        JobStateConflictError: The job already finished (HTTP 409).
    """
    res = session.execute(
        sa.update(Job)
        .where(Job.id == job_id, Job.state.in_([JobState.queued, JobState.interrupted]))
        .values(
            state=JobState.cancelled,
            cancel_requested=True,
            finished_at=utcnow(),
            message="cancelled before it started",
            cancelled_by=by,
        )
        .execution_options(synchronize_session=False)
    )
    if res.rowcount != 1:  # type: ignore[attr-defined]
        res = session.execute(
            sa.update(Job)
            .where(Job.id == job_id, Job.state == JobState.running)
            .values(cancel_requested=True, cancelled_by=by)
            .execution_options(synchronize_session=False)
        )
    session.commit()
    job = get_job(session, job_id=job_id)
    if res.rowcount != 1:  # type: ignore[attr-defined]
        raise JobStateConflictError(
            f"job {job_id} already {job.state.value}; only queued, interrupted or running jobs "
            "can be cancelled"
        )
    return job


def decide_interrupted(session: Session, *, job_id: str, resume: bool, by: str | None) -> Job:
    """An operator's decision on an ``interrupted`` robot-motion job (committed).

    Resume puts it back in the queue (the caller enqueues it), with one more attempt when it
    had used them all; abort fails it. Either is recorded with ``by`` in its message.

    Raises:
        JobNotFoundError: No such job.
        JobStateConflictError: The job is not ``interrupted`` (HTTP 409).
    """
    who = by or "the operator"
    job = get_job(session, job_id=job_id)
    if resume:
        values: dict[str, Any] = {
            "state": JobState.queued,
            "progress": 0.0,
            "max_attempts": max(job.max_attempts, job.attempts + 1),
            "message": f"resumed by {who}: it retracts the robot, then continues from its last "
            "completed segment",
        }
    else:
        values = {
            "state": JobState.failed,
            "finished_at": utcnow(),
            "error": f"aborted by {who} after its worker stopped during robot motion; what it "
            "recorded stays stored (result.checkpoint)",
        }
    res = session.execute(
        sa.update(Job)
        .where(Job.id == job_id, Job.state == JobState.interrupted)
        .values(**values)
        .execution_options(synchronize_session=False)
    )
    session.commit()
    job = get_job(session, job_id=job_id)
    if res.rowcount != 1:  # type: ignore[attr-defined]
        raise JobStateConflictError(
            f"job {job_id} is {job.state.value}; only an interrupted job can be resumed or aborted"
        )
    return job
