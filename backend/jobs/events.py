"""Job events: progress, state changes and live telemetry, fanned out to subscribers.

An event is a JSON object with ``type`` (``"state"``, ``"progress"`` or ``"telemetry"``),
``job_id`` and ``time`` (Unix time in [s]) plus:

- ``state``: ``state``, ``progress``, ``stage``, ``message``, ``error``, ``attempts`` and, once
  succeeded, ``result``. Sent on every transition; the last one of a stream has a final state.
- ``progress``: ``progress`` (fraction in [0, 1]), ``stage``, ``message``.
- ``telemetry``: ``topic`` (e.g. ``"robot.joints"``) and ``data`` (any JSON object). Not
  persisted; sent at the rate the job publishes (robot joint states at >= 20 Hz).

Two buses carry them. :class:`LocalEventBus` lives in the API process (inline backend: worker
processes pipe events to it). :class:`RedisEventBus` uses one Redis pub/sub channel per job
(dramatiq backend: workers on other machines publish, every API process subscribes).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import threading
import time
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    from backend.db import Job

log = logging.getLogger(__name__)

Event = dict[str, Any]

SUBSCRIBER_QUEUE_SIZE = 1024
"""Events buffered per subscriber; telemetry beyond this is dropped for a slow client."""


def state_event(job: Job) -> Event:
    """The ``state`` event describing ``job`` as it is now."""
    event: Event = {
        "type": "state",
        "job_id": job.id,
        "time": time.time(),
        "state": str(job.state),
        "progress": job.progress,
        "stage": job.stage,
        "message": job.message,
        "error": job.error,
        "attempts": job.attempts,
    }
    if job.result is not None:
        event["result"] = job.result
    return event


def progress_event(job_id: str, progress: float, stage: str | None, message: str | None) -> Event:
    """A ``progress`` event; ``progress`` is the fraction done in [0, 1]."""
    return {
        "type": "progress",
        "job_id": job_id,
        "time": time.time(),
        "progress": progress,
        "stage": stage,
        "message": message,
    }


def telemetry_event(job_id: str, topic: str, data: dict[str, Any]) -> Event:
    """A ``telemetry`` event carrying ``data`` under ``topic``."""
    return {
        "type": "telemetry",
        "job_id": job_id,
        "time": time.time(),
        "topic": topic,
        "data": data,
    }


def is_final(event: Event) -> bool:
    """Whether ``event`` reports a finished job (the end of a stream)."""
    return event.get("type") == "state" and event.get("state") in {
        "succeeded",
        "failed",
        "cancelled",
    }


class EventPublisher(Protocol):
    """Something events can be handed to from any thread."""

    def publish(self, event: Event) -> None: ...


class Subscription(Protocol):
    """Events of one job, as an asyncio consumer sees them."""

    async def get(self, timeout: float) -> Event | None:
        """The next event, or ``None`` when ``timeout`` [s] passed without one."""
        ...


class EventBus(EventPublisher, Protocol):
    """Publish from any thread; subscribe from asyncio code."""

    def subscribe(self, job_id: str) -> contextlib.AbstractAsyncContextManager[Subscription]:
        """An async context manager yielding a :class:`Subscription` for ``job_id``."""
        ...

    def close(self) -> None: ...


class _QueueSubscription:
    def __init__(self, queue: asyncio.Queue[Event]) -> None:
        self._queue = queue

    async def get(self, timeout: float) -> Event | None:
        try:
            return await asyncio.wait_for(self._queue.get(), timeout)
        except TimeoutError:
            return None


class LocalEventBus:
    """In-process fan-out to asyncio subscribers; ``publish`` is thread-safe."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._subs: dict[str, list[tuple[asyncio.AbstractEventLoop, asyncio.Queue[Event]]]] = {}

    def publish(self, event: Event) -> None:
        with self._lock:
            targets = list(self._subs.get(str(event.get("job_id")), ()))
        for loop, queue in targets:
            with contextlib.suppress(RuntimeError):  # the subscriber's loop has closed
                loop.call_soon_threadsafe(_put_or_drop, queue, event)

    @asynccontextmanager
    async def subscribe(self, job_id: str) -> AsyncIterator[Subscription]:
        entry = (asyncio.get_running_loop(), asyncio.Queue[Event](SUBSCRIBER_QUEUE_SIZE))
        with self._lock:
            self._subs.setdefault(job_id, []).append(entry)
        try:
            yield _QueueSubscription(entry[1])
        finally:
            with self._lock:
                subs = self._subs.get(job_id, [])
                if entry in subs:
                    subs.remove(entry)
                if not subs:
                    self._subs.pop(job_id, None)

    def subscriber_count(self, job_id: str) -> int:
        """How many subscribers ``job_id`` has (diagnostics and tests)."""
        with self._lock:
            return len(self._subs.get(job_id, ()))

    def close(self) -> None:
        with self._lock:
            self._subs.clear()


def _put_or_drop(queue: asyncio.Queue[Event], event: Event) -> None:
    try:
        queue.put_nowait(event)
    except asyncio.QueueFull:
        if event.get("type") == "state":  # never drop a state change: make room for it
            queue.get_nowait()
            queue.put_nowait(event)


def channel_name(job_id: str) -> str:
    """Redis pub/sub channel of ``job_id``'s events."""
    return f"hullscan:jobs:{job_id}:events"


class _RedisSubscription:
    def __init__(self, pubsub: Any) -> None:
        self._pubsub = pubsub

    async def get(self, timeout: float) -> Event | None:
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            msg = await self._pubsub.get_message(ignore_subscribe_messages=True, timeout=left)
            if msg is None or msg.get("type") != "message":
                continue
            try:
                event: Event = json.loads(msg["data"])
            except (ValueError, TypeError):
                log.warning("dropping malformed event on %s", msg.get("channel"))
                continue
            return event


class RedisEventBus:
    """One Redis pub/sub channel per job; works across machines.

    Args:
        url: Redis URL (``settings.broker_url``).
    """

    def __init__(self, url: str) -> None:
        import redis

        self._url = url
        self._client = redis.Redis.from_url(url, socket_timeout=5.0)

    def publish(self, event: Event) -> None:
        try:
            self._client.publish(channel_name(str(event["job_id"])), json.dumps(event))
        except Exception as exc:  # events are best effort; the database holds the truth
            log.warning("could not publish job event to Redis: %s", exc)

    @asynccontextmanager
    async def subscribe(self, job_id: str) -> AsyncIterator[Subscription]:
        import redis.asyncio as aioredis

        client = aioredis.Redis.from_url(self._url)
        pubsub = client.pubsub()
        await pubsub.subscribe(channel_name(job_id))
        try:
            yield _RedisSubscription(pubsub)
        finally:
            await pubsub.unsubscribe()
            await pubsub.aclose()
            await client.aclose()

    def close(self) -> None:
        self._client.close()
