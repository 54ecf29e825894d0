"""The inline backend: a pool of worker processes inside ``hullscan run``.

The API process owns ``settings.job_workers`` spawned processes. Each one claims queued jobs
straight from the database (atomically, so several API processes can share a database), runs
them with heartbeats and a ``SIGALRM`` time limit, and pipes events back. A wake pipe per
worker makes new jobs start at once; workers also poll, so jobs left queued by a previous run
are picked up after a restart.

The supervisor thread of the API process restarts workers that die (their running job is
re-queued or failed by the same policy as the heartbeat monitor) and kills a worker whose job
overran its time limit plus a grace period without stopping (C code ignoring the alarm).

Each worker has its own pipes: killing one (``kill -9``) cannot leave a shared queue's lock
held, which would freeze the others.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing as mp
import multiprocessing.connection as mpc
import os
import signal
import socket
import threading
import time
from dataclasses import dataclass, field
from multiprocessing.process import BaseProcess

from sqlalchemy.orm import Session, sessionmaker

from backend.core.settings import Settings

from . import lifecycle
from .events import Event, LocalEventBus, state_event
from .monitor import HeartbeatMonitor, timeout_grace_s
from .runner import make_worker_id, run_claimed
from .worker import worker_services

log = logging.getLogger(__name__)

POLL_S = 1.0
"""An idle worker looks for queued jobs at least this often, in [s]."""
SUPERVISE_S = 0.25
"""How often the supervisor checks its workers, in [s]."""
STOP_WAIT_S = 3.0
"""How long ``stop`` waits for workers to finish their job before terminating them, in [s]."""

EARLY_DEATH_S = 5.0
"""A worker dying sooner than this after its start counts as a crash loop, in [s]."""
MAX_RESPAWN_DELAY_S = 30.0

_WAKE = b"w"
_QUIT = b"q"


@dataclass
class _Slot:
    process: BaseProcess
    events: mpc.Connection
    wake: mpc.Connection
    worker_id: str
    spawned_at: float = field(default_factory=time.monotonic)
    closed: bool = False
    crashes: int = 0
    died_at: float | None = None


class InlineBackend:
    """Worker processes supervised by the API process.

    Args:
        settings: ``job_workers``, heartbeat and timeout settings.
        session_factory: Database sessions of the API process (its URL is given to workers,
            which open their own artifact store with :func:`~backend.jobs.worker.worker_services`).
        stop_wait_s: How long :meth:`stop` lets running jobs finish before terminating, in [s].
    """

    def __init__(
        self,
        *,
        settings: Settings,
        session_factory: sessionmaker[Session],
        stop_wait_s: float = STOP_WAIT_S,
    ) -> None:
        self.stop_wait_s = stop_wait_s
        self.settings = settings
        self.session_factory = session_factory
        self.events = LocalEventBus()
        self._db_url = _engine_url(session_factory)
        self._ctx = mp.get_context("spawn")
        self._lock = threading.Lock()
        self._slots: list[_Slot] = []
        self._stopping = threading.Event()
        self._threads: list[threading.Thread] = []
        self._monitor = HeartbeatMonitor(
            settings=settings,
            session_factory=session_factory,
            events=self.events,
            on_requeue=self.enqueue,
            enforce_timeouts=False,
        )

    # -- public ---------------------------------------------------------------------------------

    def start(self) -> None:
        """Spawn the workers and start the supervisor, event pump and heartbeat monitor."""
        if self._threads:
            return
        self._stopping.clear()
        with self._lock:
            self._slots = [self._spawn() for _ in range(self.settings.job_workers)]
        for target, name in ((self._pump, "job-event-pump"), (self._supervise, "job-supervisor")):
            t = threading.Thread(target=target, name=name, daemon=True)
            t.start()
            self._threads.append(t)
        self._monitor.start()

    def stop(self) -> None:
        """Stop the workers; jobs they were running go back to the queue (uncounted)."""
        if not self._threads:
            return
        self._stopping.set()
        self._monitor.stop()
        with self._lock:
            slots = list(self._slots)
        for slot in slots:
            _write(slot.wake, _QUIT)
        deadline = time.monotonic() + self.stop_wait_s
        for slot in slots:
            slot.process.join(max(0.0, deadline - time.monotonic()))
        for slot in slots:
            if slot.process.is_alive():
                slot.process.terminate()
                slot.process.join(5.0)
            if slot.process.is_alive():
                slot.process.kill()
                slot.process.join(5.0)
            for job_id, attempt in lifecycle.running_for_worker(
                self.session_factory, worker_id=slot.worker_id
            ):
                job = lifecycle.release(
                    self.session_factory, job_id=job_id, attempt=attempt, reason="the API shut down"
                )
                if job is not None:
                    self.events.publish(state_event(job))
        for t in self._threads:
            t.join(5.0)
        self._threads.clear()
        with self._lock:
            for slot in self._slots:
                _close(slot)
            self._slots.clear()

    def enqueue(self, job_id: str) -> None:
        """Wake every idle worker; one of them claims ``job_id`` (or an older queued job)."""
        with self._lock:
            slots = list(self._slots)
        for slot in slots:
            _write(slot.wake, _WAKE)

    def worker_pids(self) -> list[int]:
        """Pids of the live worker processes."""
        with self._lock:
            return [s.process.pid for s in self._slots if s.process.pid is not None]

    # -- internals ------------------------------------------------------------------------------

    def _spawn(self) -> _Slot:
        events_r, events_w = self._ctx.Pipe(duplex=False)
        wake_r, wake_w = self._ctx.Pipe(duplex=False)
        os.set_blocking(wake_w.fileno(), False)
        proc = self._ctx.Process(
            target=_worker_main,
            args=(self.settings, self._db_url, events_w, wake_r, os.getpid()),
            name="hullscan-job-worker",
            daemon=True,
        )
        proc.start()
        events_w.close()
        wake_r.close()
        worker_id = f"inline:{socket.gethostname()}:{proc.pid}"[:128]
        return _Slot(process=proc, events=events_r, wake=wake_w, worker_id=worker_id)

    def _pump(self) -> None:
        while not self._stopping.is_set():
            with self._lock:
                readers = {s.events: s for s in self._slots if not s.closed}
            if not readers:
                time.sleep(0.1)
                continue
            for conn in mpc.wait(list(readers), timeout=0.2):
                assert isinstance(conn, mpc.Connection)
                slot = readers[conn]
                try:
                    event: Event = conn.recv()
                except (EOFError, OSError):
                    slot.closed = True
                    continue
                self.events.publish(event)

    def _supervise(self) -> None:
        last_overdue = 0.0
        while not self._stopping.wait(SUPERVISE_S):
            try:
                self._replace_dead()
                if time.monotonic() - last_overdue >= 1.0:
                    last_overdue = time.monotonic()
                    self._kill_overdue()
            except Exception:
                log.exception("job supervisor pass failed")

    def _replace_dead(self) -> None:
        with self._lock:
            dead = [(i, s) for i, s in enumerate(self._slots) if not s.process.is_alive()]
        for index, slot in dead:
            if self._stopping.is_set():
                return
            code = slot.process.exitcode
            how = (
                f"killed by signal {-code}"
                if code is not None and code < 0
                else f"exit code {code}"
            )
            reason = f"worker process {slot.process.pid} died ({how}) while running the job"
            for job_id, attempt in lifecycle.running_for_worker(
                self.session_factory, worker_id=slot.worker_id
            ):
                job = lifecycle.recover(
                    self.session_factory, job_id=job_id, attempt=attempt, reason=reason
                )
                if job is not None:
                    self.events.publish(state_event(job))
            # A worker that dies right after starting (broken import) is restarted with a
            # growing delay instead of in a tight loop.
            now = time.monotonic()
            if slot.died_at is None:
                slot.died_at = now
                early = now - slot.spawned_at < EARLY_DEATH_S
                slot.crashes = slot.crashes + 1 if early else 0
            delay = min(MAX_RESPAWN_DELAY_S, 2.0 ** (slot.crashes - 1)) if slot.crashes else 0.0
            if now - slot.died_at < delay:
                continue
            crashes = slot.crashes
            log.warning("inline job worker %s exited (%s); starting a new one", slot.worker_id, how)
            fresh = self._spawn()
            fresh.crashes = crashes
            with self._lock:
                self._slots[index] = fresh
            _close(slot)
            self.enqueue("")

    def _kill_overdue(self) -> None:
        with self._lock:
            by_id = {s.worker_id: s for s in self._slots}
        overdue = lifecycle.overdue_jobs(
            self.session_factory,
            default_timeout_s=self.settings.job_timeout_s,
            grace_s=timeout_grace_s(self.settings),
            worker_ids=set(by_id),
        )
        for job_id, attempt, worker_id, limit in overdue:
            slot = by_id.get(worker_id or "")
            if slot is None:
                continue
            log.warning("job %s overran %g s; killing worker %s", job_id, limit, worker_id)
            slot.process.kill()
            slot.process.join(5.0)
            job = lifecycle.fail(
                self.session_factory,
                job_id=job_id,
                attempt=attempt,
                error=f"timed out after {limit:g} s (the worker did not stop and was killed)",
            )
            if job is not None:
                self.events.publish(state_event(job))


def _engine_url(factory: sessionmaker[Session]) -> str:
    bind = factory.kw.get("bind")
    if bind is None:
        raise RuntimeError("the session factory must be bound to an engine")
    url: str = bind.url.render_as_string(hide_password=False)
    return url


def _write(conn: mpc.Connection, token: bytes) -> None:
    # Raw single-byte writes on a non-blocking fd: atomic, never block the API, and a full
    # pipe already means "wake up".
    with contextlib.suppress(BlockingIOError, BrokenPipeError, OSError):
        os.write(conn.fileno(), token)


def _close(slot: _Slot) -> None:
    for conn in (slot.events, slot.wake):
        with contextlib.suppress(OSError):
            conn.close()


# -- the worker process ---------------------------------------------------------------------------


class _PipeSink:
    def __init__(self, conn: mpc.Connection) -> None:
        self._conn = conn
        self._lock = threading.Lock()

    def publish(self, event: Event) -> None:
        with self._lock, contextlib.suppress(OSError):
            self._conn.send(event)


def _drain(wake: mpc.Connection, timeout: float) -> bool:
    """Wait up to ``timeout`` for tokens; returns whether a quit token arrived."""
    if not wake.poll(timeout):
        return False
    try:
        data = os.read(wake.fileno(), 4096)
    except BlockingIOError:
        return False
    return _QUIT in data or data == b""  # b"" = the API closed its end


def _worker_main(
    settings: Settings, db_url: str, events: mpc.Connection, wake: mpc.Connection, parent_pid: int
) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C goes to the API, which stops us
    sink = _PipeSink(events)
    worker_id = make_worker_id("inline")
    with worker_services(settings, database_url=db_url) as services:
        quit_seen = False
        while not quit_seen and os.getppid() == parent_pid:
            quit_seen = _drain(wake, POLL_S)
            while not quit_seen:
                claim = lifecycle.claim_next(services.session_factory, worker_id=worker_id)
                if claim is None:
                    break
                run_claimed(
                    claim,
                    settings=settings,
                    session_factory=services.session_factory,
                    store=services.store,
                    events=sink,
                    use_alarm=True,
                )
                quit_seen = _drain(wake, 0.0)
