"""The dramatiq backend: jobs travel as ``hullscan_run_job(job_id)`` messages on Redis.

The API inserts the row and sends a message; ``hullscan worker`` processes consume it, claim
the job with the same atomic update as the inline pool (a redelivered message finds the job
no longer queued and is dropped) and run it. Job state lives in the database; events go
through one Redis pub/sub channel per job.

Dramatiq's own retries and time limit are off: a failing job function fails its job (retrying
it would repeat the same mistake), worker deaths are retried by the heartbeat monitor, and the
time limit is enforced per job (an asynchronous exception in the worker thread, backed by the
monitor failing the row).
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import multiprocessing as mp
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import dramatiq
from dramatiq.brokers.redis import RedisBroker
from dramatiq.middleware import TimeLimit, default_middleware
from sqlalchemy.orm import Session, sessionmaker

from backend.core.settings import Settings
from backend.db import make_engine, make_session_factory

from . import lifecycle
from .errors import JobTimedOut
from .events import RedisEventBus
from .monitor import HeartbeatMonitor
from .runner import make_worker_id, run_claimed
from .worker import WorkerServices, worker_services

log = logging.getLogger(__name__)

ACTOR_NAME = "hullscan_run_job"


def default_queue_name() -> str:
    """The queue jobs go to: ``settings.job_queue`` (``$HULLSCAN_JOB_QUEUE``, default ``hullscan``).

    Separate queues let several deployments (or test runs) share one Redis. Read afresh so a
    worker started with another environment uses its own queue.
    """
    return Settings().job_queue


def make_broker(settings: Settings, queue_name: str) -> RedisBroker:
    """A Redis broker with hullscan's middleware (no dramatiq retries or time limit)."""
    middleware = [m() for m in default_middleware if m is not TimeLimit]
    new_broker: Callable[..., RedisBroker] = RedisBroker  # its __init__ is not annotated
    broker = new_broker(
        url=settings.broker_url,
        middleware=middleware,
        # Prefetched messages of a dead worker come back after this (ms); keep it near ours.
        heartbeat_timeout=int(max(10.0, 2 * settings.heartbeat_timeout_s) * 1000),
    )
    broker.declare_queue(queue_name)
    return broker


def job_message(job_id: str, queue_name: str) -> dramatiq.Message[Any]:
    """The ``hullscan_run_job(job_id)`` message for ``queue_name``."""
    return dramatiq.Message(
        queue_name=queue_name, actor_name=ACTOR_NAME, args=(job_id,), kwargs={}, options={}
    )


class DramatiqBackend:
    """Submits jobs to Redis; the API process runs the heartbeat monitor.

    Args:
        settings: ``broker_url`` and heartbeat settings.
        session_factory: Database sessions (workers open their own, and their artifact store,
            with :func:`~backend.jobs.worker.worker_services`).
        queue_name: Queue to use; :func:`default_queue_name` when omitted.
    """

    def __init__(
        self,
        *,
        settings: Settings,
        session_factory: sessionmaker[Session],
        queue_name: str | None = None,
    ) -> None:
        self.settings = settings
        self.session_factory = session_factory
        self.queue_name = queue_name or default_queue_name()
        self.broker = make_broker(settings, self.queue_name)
        self.events = RedisEventBus(settings.broker_url)
        self._monitor = HeartbeatMonitor(
            settings=settings,
            session_factory=session_factory,
            events=self.events,
            on_requeue=self.enqueue,
            enforce_timeouts=True,
        )
        self._started = False

    def start(self) -> None:
        """Start the monitor and re-send every queued job (in case a message was lost)."""
        if self._started:
            return
        self._started = True
        self._monitor.start()
        for job_id in lifecycle.queued_ids(self.session_factory):
            self.enqueue(job_id)

    def stop(self) -> None:
        if not self._started:
            return
        self._started = False
        self._monitor.stop()
        self.events.close()
        self.broker.close()

    def enqueue(self, job_id: str) -> None:
        """Send the ``hullscan_run_job(job_id)`` message."""
        self.broker.enqueue(job_message(job_id, self.queue_name))


# -- worker side ----------------------------------------------------------------------------------


@contextlib.contextmanager
def interrupt_after(timeout_s: float) -> Iterator[None]:
    """Raise :class:`JobTimedOut` in the calling thread once ``timeout_s`` passes.

    Like dramatiq's TimeLimit: an asynchronous exception, delivered when the thread next runs
    Python bytecode (a long C call finishes first; the monitor fails the row meanwhile).
    """
    tid = threading.get_ident()
    fired = threading.Event()

    def _fire() -> None:
        fired.set()
        ctypes.pythonapi.PyThreadState_SetAsyncExc(
            ctypes.c_ulong(tid), ctypes.py_object(JobTimedOut)
        )

    timer = threading.Timer(timeout_s, _fire)
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()
        if fired.is_set():  # the exception may still be pending; clear it
            ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(tid), None)


def _declare_actor(broker: RedisBroker, queue_name: str, services: WorkerServices) -> None:
    settings, factory = services.settings, services.session_factory
    events = RedisEventBus(settings.broker_url)

    def hullscan_run_job(job_id: str) -> None:
        claim = lifecycle.claim(factory, job_id=job_id, worker_id=make_worker_id("dramatiq"))
        if claim is None:
            log.info(
                "job %s is not queued (done, running elsewhere or gone); dropping message", job_id
            )
            return
        timeout = claim.timeout_s or settings.job_timeout_s
        with interrupt_after(timeout):
            run_claimed(
                claim,
                settings=settings,
                session_factory=factory,
                store=services.store,
                events=events,
            )

    declare = dramatiq.actor(
        actor_name=ACTOR_NAME, queue_name=queue_name, broker=broker, max_retries=0
    )
    declare(hullscan_run_job)


def worker_process_main(settings: Settings, queue_name: str, threads: int) -> None:
    """One worker process: dramatiq consumer threads running jobs until SIGTERM."""
    with worker_services(settings) as services:
        broker = make_broker(settings, queue_name)
        _declare_actor(broker, queue_name, services)
        stop = threading.Event()
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
        signal.signal(signal.SIGINT, lambda *_: stop.set())
        worker = dramatiq.Worker(broker, queues={queue_name}, worker_threads=threads)
        worker.queue_prefetch = threads  # no job waits in a buffer of a worker that may die
        worker.start()
        log.info(
            "dramatiq worker %d consuming %r with %d thread(s)", os.getpid(), queue_name, threads
        )
        try:
            while not stop.wait(1.0):
                pass
        finally:
            worker.stop(timeout=5000)
            broker.close()


def run_worker(*, settings: Settings, processes: int, threads: int, queue_name: str) -> int:
    """Run ``processes`` worker processes until SIGTERM/SIGINT, restarting any that die.

    Also runs a heartbeat monitor, so jobs of dead workers are recovered without an API.

    Returns:
        The exit code (0 after an orderly stop).
    """
    ctx = mp.get_context("spawn")
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())

    def spawn() -> mp.process.BaseProcess:
        p = ctx.Process(
            target=worker_process_main, args=(settings, queue_name, threads), name="hullscan-worker"
        )
        p.start()
        return p

    engine = make_engine(settings.resolved_database_url)
    factory = make_session_factory(engine)
    broker = make_broker(settings, queue_name)

    def requeue(job_id: str) -> None:
        broker.enqueue(job_message(job_id, queue_name))

    events = RedisEventBus(settings.broker_url)
    monitor = HeartbeatMonitor(
        settings=settings,
        session_factory=factory,
        events=events,
        on_requeue=requeue,
        enforce_timeouts=True,
    )
    procs = [spawn() for _ in range(processes)]
    monitor.start()
    try:
        while not stop.wait(0.5):
            for i, p in enumerate(procs):
                if not p.is_alive():
                    log.warning("worker process %s exited (code %s); restarting", p.pid, p.exitcode)
                    procs[i] = spawn()
    finally:
        monitor.stop()
        for p in procs:
            if p.is_alive():
                p.terminate()
        deadline = time.monotonic() + 15.0
        for p in procs:
            p.join(max(0.1, deadline - time.monotonic()))
            if p.is_alive():
                p.kill()
        broker.close()
        events.close()
        engine.dispose()
    return 0
