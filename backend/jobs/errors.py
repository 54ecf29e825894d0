"""Errors of the job engine. ``JobError`` is the package's base."""

from __future__ import annotations

from backend.core.errors import ConflictError, HullscanError, InvalidInputError, NotFoundError


class JobError(HullscanError):
    """Base of every error the job engine raises on purpose."""


class UnknownJobKindError(JobError, InvalidInputError):
    """A job was submitted with a kind nobody registered; the message lists the valid kinds."""


class InvalidJobParamsError(JobError, InvalidInputError):
    """A job's params failed validation against its kind's model (``field`` = ``params.<path>``)."""


class JobNotFoundError(JobError, NotFoundError):
    """No job has the requested id."""


class JobStateConflictError(JobError, ConflictError):
    """The request does not fit the job's state (cancelling a finished job)."""


class JobCancelled(JobError):  # noqa: N818 - a control-flow signal, named like arq's
    """Raised inside a running job by ``JobContext.check_cancelled`` after a cancel request."""


class JobTimedOut(JobError):  # noqa: N818
    """Raised inside a running job when its wall-clock limit has passed."""

    def __init__(self, message: str = "the job's time limit has passed") -> None:
        # Also raised as a bare class by an asynchronous exception (no arguments).
        super().__init__(message)


class JobLost(JobError):  # noqa: N818
    """The worker no longer owns the job (it was re-queued or failed by the heartbeat monitor)."""
