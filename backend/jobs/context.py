"""What a running job sees: its id, services, progress reporting, cancellation and telemetry."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from sqlalchemy.orm import Session, sessionmaker

from backend.core.settings import Settings
from backend.storage import ArtifactStore

from . import lifecycle
from .errors import JobCancelled, JobError, JobLost, JobTimedOut
from .events import EventPublisher, progress_event, telemetry_event

if TYPE_CHECKING:
    from backend.hardware import CellProvider

PERSIST_INTERVAL_S = 0.5
"""Shortest time between two progress writes to the database, in [s]."""
PUBLISH_INTERVAL_S = 0.1
"""Shortest time between two published progress events, in [s]."""
CANCEL_POLL_S = 0.25
"""``check_cancelled`` reads the database at most this often, in [s]."""

_cell: CellProvider | None = None
_cell_factory: Callable[[Settings], CellProvider] | None = None


def use_cell_factory(factory: Callable[[Settings], CellProvider]) -> None:
    """Name how this process builds its cell from the settings (the wiring calls this)."""
    global _cell_factory
    _cell_factory = factory


def install_cell(cell: CellProvider | None) -> None:
    """Make ``cell`` this process's cell (None: build it again from the settings when asked)."""
    global _cell
    _cell = cell


def process_cell(settings: Settings | None = None) -> CellProvider:
    """This process's cell: the installed one, else built from ``settings.cell``.

    Raises:
        JobError: No wiring said how to build a cell in this process.
    """
    global _cell
    if _cell is None:
        if _cell_factory is None:
            raise JobError("no cell is configured in this process")
        from backend.core.settings import get_settings

        _cell = _cell_factory(settings or get_settings())
    return _cell


class JobContext:
    """Handed to every job function as its first argument.

    Attributes:
        job_id: Id of the job row.
        attempt: 1 for the first run, 2 after a re-queue ...
        settings: The worker's settings.
        session_factory: Database sessions for the job's own rows (plans, scans ...).
        store: The artifact store.
        deadline: ``time.monotonic()`` value after which the job has timed out.
        cell: The cell the job drives (``settings.cell``; :func:`process_cell` when omitted).
    """

    def __init__(
        self,
        *,
        job_id: str,
        attempt: int,
        settings: Settings,
        session_factory: sessionmaker[Session],
        store: ArtifactStore,
        events: EventPublisher,
        timeout_s: float,
        cell: CellProvider | None = None,
    ) -> None:
        self.job_id = job_id
        self.attempt = attempt
        self.settings = settings
        self.session_factory = session_factory
        self.store = store
        self.timeout_s = timeout_s
        self.deadline = time.monotonic() + timeout_s
        self._events = events
        self._cell = cell
        self._lock = threading.Lock()
        self._cancel = False
        self._lost = False
        self._last_poll = 0.0
        self._last_persist = 0.0
        self._last_publish = 0.0
        self._progress: tuple[float, str | None, str | None] = (0.0, None, None)
        self._persisted: tuple[float, str | None, str | None] | None = None

    @property
    def cell(self) -> CellProvider:
        """The cell the job drives (built on first use when none was given)."""
        if self._cell is None:
            self._cell = process_cell(self.settings)
        return self._cell

    def report(self, fraction: float, stage: str | None = None, message: str | None = None) -> None:
        """Record progress; rate-limited so jobs may call it as often as they like.

        Args:
            fraction: Fraction done in [0, 1] (clipped).
            stage: Short name of the current stage (``"ik"``, ``"sweep 3/12"``); a change of
                stage is persisted and published at once.
            message: Optional human-readable detail.

        Raises:
            JobError: ``fraction`` is not a finite number.
        """
        if not math.isfinite(fraction):
            raise JobError(f"progress fraction must be a finite number in [0, 1], got {fraction}")
        fraction = min(1.0, max(0.0, float(fraction)))
        now = time.monotonic()
        with self._lock:
            stage_changed = stage != self._progress[1]
            self._progress = (fraction, stage, message)
            publish = (
                stage_changed or fraction >= 1.0 or now - self._last_publish >= PUBLISH_INTERVAL_S
            )
            persist = (
                stage_changed or fraction >= 1.0 or now - self._last_persist >= PERSIST_INTERVAL_S
            )
            if publish:
                self._last_publish = now
            if persist:
                self._last_persist = now
        if publish:
            self._events.publish(progress_event(self.job_id, fraction, stage, message))
        if persist:
            self._persist()

    def _persist(self) -> None:
        with self._lock:
            progress = self._progress
            if progress == self._persisted:
                return
            self._persisted = progress
        res = lifecycle.beat(
            self.session_factory, job_id=self.job_id, attempt=self.attempt, progress=progress
        )
        self._absorb(res)

    def heartbeat(self) -> None:
        """Refresh the heartbeat and flush unsaved progress (the heartbeat thread calls this)."""
        with self._lock:
            pending = self._progress if self._progress != self._persisted else None
            self._persisted = self._progress
        res = lifecycle.beat(
            self.session_factory, job_id=self.job_id, attempt=self.attempt, progress=pending
        )
        self._absorb(res)

    def _absorb(self, res: lifecycle.BeatResult) -> None:
        with self._lock:
            self._lost = self._lost or not res.owned
            self._cancel = self._cancel or res.cancel_requested

    def check_cancelled(self) -> None:
        """Stop here if the job should stop; call it between units of work.

        Raises:
            JobCancelled: A cancel was requested.
            JobTimedOut: The job ran past its time limit.
            JobLost: The heartbeat monitor gave this attempt up (re-queued or failed it).
        """
        now = time.monotonic()
        if now - self._last_poll >= CANCEL_POLL_S:
            self._last_poll = now
            self._absorb(
                lifecycle.poll(self.session_factory, job_id=self.job_id, attempt=self.attempt)
            )
        with self._lock:
            lost, cancel = self._lost, self._cancel
        if lost:
            raise JobLost(
                f"job {self.job_id} attempt {self.attempt} is no longer owned by this worker"
            )
        if cancel:
            raise JobCancelled(f"job {self.job_id} was cancelled")
        if now > self.deadline:
            raise JobTimedOut(f"timed out after {self.timeout_s:g} s")

    def read_checkpoint(self) -> dict[str, Any] | None:
        """The durable progress an earlier attempt of this job saved, or None."""
        return lifecycle.read_checkpoint(self.session_factory, job_id=self.job_id)

    def save_checkpoint(
        self, checkpoint: dict[str, Any], *, session: Session | None = None
    ) -> None:
        """Save durable progress (JSON) that a later attempt reads back (fenced: only while
        this attempt owns the job). ``session``: commit it with that session's rows.

        Raises:
            JobLost: The attempt no longer owns the job.
        """
        owned = lifecycle.save_checkpoint(
            self.session_factory,
            job_id=self.job_id,
            attempt=self.attempt,
            checkpoint=checkpoint,
            session=session,
        )
        if not owned:
            with self._lock:
                self._lost = True
            raise JobLost(
                f"job {self.job_id} attempt {self.attempt} is no longer owned by this worker"
            )

    def publish(self, event_type: str, data: dict[str, Any]) -> None:
        """Send live telemetry to subscribers (not persisted).

        Args:
            event_type: Topic, e.g. ``"robot.joints"``.
            data: JSON-able payload, e.g. ``{"q": [...6 joint angles in rad...], "t": 1.25}``.
        """
        self._events.publish(telemetry_event(self.job_id, event_type, data))
