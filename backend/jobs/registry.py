"""Job kinds: plain functions registered by name (the arq/dramatiq pattern).

A kind is ``fn(ctx: JobContext, params: Model) -> dict``; the model is a pydantic class that
validates the submitted params at the boundary, and the dict is the JSON result (row ids,
artifact digests, numbers).

Example:
    >>> class SleepParams(BaseModel):
    ...     seconds: float = 1.0
    >>> @job_kind("demo.sleep", params=SleepParams)
    ... def demo_sleep(ctx: JobContext, params: SleepParams) -> dict[str, Any]:
    ...     return {"slept_s": params.seconds}
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeVar

from pydantic import BaseModel

from .errors import JobError, UnknownJobKindError

if TYPE_CHECKING:
    from .context import JobContext

P = TypeVar("P", bound=BaseModel)
JobFn = Callable[["JobContext", Any], dict[str, Any]]


@dataclass(frozen=True)
class JobKind:
    """One registered kind.

    Attributes:
        name: Dotted name clients submit (``"plan"``, ``"selftest.sleep"``).
        fn: The job function.
        params: Pydantic model of the params.
        description: First paragraph of the function's docstring.
        moves_robot: The job drives the robot: after a worker crash it waits for an
            operator (state ``interrupted``) instead of being re-run by itself.
    """

    name: str
    fn: JobFn
    params: type[BaseModel]
    description: str
    moves_robot: bool = False

    def params_schema(self) -> dict[str, Any]:
        """JSON schema of the params (what ``GET /jobs/kinds`` shows)."""
        return self.params.model_json_schema()


# The registry is process-wide by design: decorators fill it at import time, exactly like
# dramatiq's actor registry; `kinds.load_kinds()` imports the defining modules.
_REGISTRY: dict[str, JobKind] = {}


def job_kind(
    name: str, *, params: type[P], moves_robot: bool = False
) -> Callable[
    [Callable[[JobContext, P], dict[str, Any]]], Callable[[JobContext, P], dict[str, Any]]
]:
    """Register ``fn`` as the job kind ``name`` whose params validate against ``params``.

    Args:
        name: Unique kind name, 1-64 characters.
        params: Pydantic model class of the params.
        moves_robot: The job drives the robot (see :attr:`JobKind.moves_robot`).

    Returns:
        A decorator returning the function unchanged.

    Raises:
        JobError: ``name`` is empty, too long, or already registered to another function.
    """
    if not name or len(name) > 64:
        raise JobError(f"job kind name must be 1-64 characters, got {name!r}")
    if not (isinstance(params, type) and issubclass(params, BaseModel)):
        raise JobError(f"params of job kind {name!r} must be a pydantic model class")

    def decorate(
        fn: Callable[[JobContext, P], dict[str, Any]],
    ) -> Callable[[JobContext, P], dict[str, Any]]:
        existing = _REGISTRY.get(name)
        qualname = f"{fn.__module__}.{fn.__qualname__}"
        if existing is not None:
            old = f"{existing.fn.__module__}.{existing.fn.__qualname__}"
            if old != qualname:
                raise JobError(f"job kind {name!r} is already registered by {old}")
        doc = (fn.__doc__ or "").strip().split("\n\n", 1)[0]
        _REGISTRY[name] = JobKind(
            name=name,
            fn=fn,
            params=params,
            description=" ".join(doc.split()),
            moves_robot=moves_robot,
        )
        return fn

    return decorate


def moves_robot(name: str) -> bool:
    """Whether the kind ``name`` drives the robot (False for an unknown kind)."""
    kind = _REGISTRY.get(name)
    return kind is not None and kind.moves_robot


def get_kind(name: str) -> JobKind:
    """The kind registered as ``name``.

    Raises:
        UnknownJobKindError: No such kind (``field="kind"``); the message lists the valid ones.
    """
    try:
        return _REGISTRY[name]
    except KeyError:
        valid = ", ".join(sorted(_REGISTRY)) or "(none registered)"
        raise UnknownJobKindError(
            f"unknown job kind {name!r}; valid kinds: {valid}", field="kind"
        ) from None


def registered_kinds() -> list[JobKind]:
    """Every registered kind, sorted by name."""
    return [_REGISTRY[k] for k in sorted(_REGISTRY)]
