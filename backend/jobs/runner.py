"""Running one claimed attempt: heartbeats, time limit, and the recorded outcome."""

from __future__ import annotations

import json
import logging
import os
import signal
import socket
import threading
import traceback
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Any

from pydantic import ValidationError
from sqlalchemy.orm import Session, sessionmaker

from backend.core.settings import Settings
from backend.db import Job, JobState
from backend.storage import ArtifactStore

from . import lifecycle
from .context import JobContext
from .errors import JobCancelled, JobError, JobLost, JobTimedOut
from .events import EventPublisher, state_event
from .registry import get_kind

log = logging.getLogger(__name__)

MAX_ERROR_CHARS = 500
MAX_TRACEBACK_CHARS = 8000


def make_worker_id(prefix: str) -> str:
    """``prefix:host:pid[:thread]`` — names the process (and thread) running an attempt."""
    ident = f"{prefix}:{socket.gethostname()}:{os.getpid()}"
    if threading.current_thread() is not threading.main_thread():
        ident += f":{threading.get_ident()}"
    return ident[:128]


def one_line_error(exc: BaseException) -> str:
    """``Type: first line of the message`` — what the job's ``error`` column shows."""
    text = str(exc).strip().splitlines()
    head = f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__
    return head[:MAX_ERROR_CHARS]


class _Heartbeat(threading.Thread):
    def __init__(self, ctx: JobContext, interval_s: float) -> None:
        super().__init__(name=f"heartbeat-{ctx.job_id}", daemon=True)
        self._ctx = ctx
        self._interval = interval_s
        self._halt = threading.Event()

    def run(self) -> None:
        while not self._halt.wait(self._interval):
            try:
                self._ctx.heartbeat()
            except Exception as exc:  # a database hiccup must not kill the job
                log.warning("heartbeat of job %s failed: %s", self._ctx.job_id, exc)

    def stop(self) -> None:
        self._halt.set()
        self.join(timeout=5.0)


@contextmanager
def _alarm(timeout_s: float) -> Iterator[None]:
    """Raise :class:`JobTimedOut` in the main thread when ``timeout_s`` passes (POSIX)."""

    def _on_alarm(_sig: int, _frame: FrameType | None) -> None:
        raise JobTimedOut(f"timed out after {timeout_s:g} s")

    previous = signal.signal(signal.SIGALRM, _on_alarm)
    signal.setitimer(signal.ITIMER_REAL, timeout_s)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def run_claimed(
    claim: lifecycle.Claim,
    *,
    settings: Settings,
    session_factory: sessionmaker[Session],
    store: ArtifactStore,
    events: EventPublisher,
    use_alarm: bool = False,
    timeout_exceptions: tuple[type[BaseException], ...] = (),
) -> JobState | None:
    """Run a claimed attempt to its end and record the outcome.

    Args:
        claim: What :func:`lifecycle.claim` returned.
        settings: Worker settings (heartbeat interval, default timeout).
        session_factory: Database sessions.
        store: Artifact store handed to the job.
        events: Where progress/state/telemetry events go.
        use_alarm: Enforce the time limit with ``SIGALRM`` (only from a process's main thread).
        timeout_exceptions: Extra exception types meaning "time limit hit" (dramatiq's
            ``TimeLimitExceeded``).

    Returns:
        The final state recorded, or ``None`` when the attempt was no longer ours.
    """
    timeout_s = claim.timeout_s or settings.job_timeout_s
    ctx = JobContext(
        job_id=claim.job_id,
        attempt=claim.attempt,
        settings=settings,
        session_factory=session_factory,
        store=store,
        events=events,
        timeout_s=timeout_s,
    )
    _publish_row(session_factory, claim.job_id, events)
    beat = _Heartbeat(ctx, settings.heartbeat_interval_s)
    beat.start()
    outcome: dict[str, Any]
    try:
        try:
            kind = get_kind(claim.kind)
            params = kind.params.model_validate(claim.params)
            with _alarm(timeout_s) if use_alarm else _nullcontext():
                result = kind.fn(ctx, params)
            outcome = {"state": JobState.succeeded, "result": _json_result(claim.kind, result)}
        except JobLost:
            outcome = {"state": None}
        except JobCancelled:
            outcome = {"state": JobState.cancelled, "message": "cancelled on request"}
        except (JobTimedOut, *timeout_exceptions):  # type: ignore[misc]
            outcome = {"state": JobState.failed, "error": f"timed out after {timeout_s:g} s"}
        except ValidationError as exc:
            outcome = {
                "state": JobState.failed,
                "error": f"invalid params: {exc.errors()[0]['msg']}",
            }
        except Exception as exc:
            tb = traceback.format_exc()
            log.error("job %s (%s) failed:\n%s", claim.job_id, claim.kind, tb)
            outcome = {
                "state": JobState.failed,
                "error": one_line_error(exc),
                "message": tb[-MAX_TRACEBACK_CHARS:],
            }
    finally:
        beat.stop()
    state: JobState | None = outcome.pop("state")
    if state is None:
        log.warning(
            "job %s attempt %d was taken over; dropping its outcome", claim.job_id, claim.attempt
        )
        return None
    job = lifecycle.finish(
        session_factory, job_id=claim.job_id, attempt=claim.attempt, state=state, **outcome
    )
    if job is None:
        log.warning("job %s attempt %d ended after it was taken over", claim.job_id, claim.attempt)
        return None
    events.publish(state_event(job))
    return state


@contextmanager
def _nullcontext() -> Iterator[None]:
    yield


def _json_result(kind: str, result: Any) -> dict[str, Any]:
    if not isinstance(result, dict):
        raise JobError(f"job kind {kind!r} must return a dict, got {type(result).__name__}")
    try:
        # Round-trip so numpy scalars and the like fail here, not in the database driver.
        out: dict[str, Any] = json.loads(json.dumps(result))
    except (TypeError, ValueError) as exc:
        raise JobError(f"result of job kind {kind!r} is not JSON: {exc}") from exc
    return out


def _publish_row(factory: sessionmaker[Session], job_id: str, events: EventPublisher) -> None:
    with factory() as session:
        job = session.get(Job, job_id)
        if job is not None:
            events.publish(state_event(job))
