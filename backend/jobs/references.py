"""What a job's params may name: stored rows by id and registered names, never a server path.

Job params come from clients (``POST /jobs``, ``hullscan jobs submit``, the viewer); the worker
that runs a job reads server files. So a param names a row of the database (``capture_id``,
``plan_id``: 32 hex characters), whose bytes are artifacts of the store, or a name from a fixed
registry (a built-in scene, a built-in tool calibration). Anything else is a validation error
of the kind's params model, so ``POST /jobs`` answers 422 and no job row is written; no string
from a client reaches ``open()`` or ``Path()`` in the worker (issue 13, item 2).

The types here are ``Annotated`` strings for the params models; the readers turn a validated id
into the bytes the job needs, through the database and the artifact store only.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Sequence
from typing import Annotated, Any

from pydantic import AfterValidator, Field, StringConstraints
from sqlalchemy.orm import Session

from backend.db import crud
from backend.storage import ArtifactStore, StorageError

from .errors import JobError

ROW_ID_PATTERN = r"^[0-9a-f]{32}$"
"""A row id as the database makes it (``uuid4().hex``)."""


def _row_id(value: str) -> str:
    if re.fullmatch(ROW_ID_PATTERN, value) is None:
        raise ValueError("must be a row id: 32 lowercase hex characters (not a path or digest)")
    return value


RowId = Annotated[
    str,
    AfterValidator(_row_id),
    Field(
        description="A row id (32 lowercase hex characters).",
        json_schema_extra={"pattern": ROW_ID_PATTERN},
    ),
]
"""A stored row named by its id; a path, a digest or anything else does not validate."""


def registered(what: str, names: Callable[[], Sequence[str]]) -> AfterValidator:
    """A validator admitting only the names ``names()`` lists.

    Args:
        what: What a name names, for the message (``"scene"``).
        names: The registered names, read at validation time.

    The message lists what is valid: ``unknown scene 'x'; built-in scenes: a, b``.
    """

    def check(value: str) -> str:
        valid = list(names())
        if value not in valid:
            raise ValueError(f"unknown {what} {value!r}; built-in {what}s: {', '.join(valid)}")
        return value

    return AfterValidator(check)


def enum_schema(names: Callable[[], Sequence[str]]) -> Callable[[dict[str, Any]], None]:
    """A ``json_schema_extra`` hook listing the registered names as the schema's ``enum``."""

    def extra(schema: dict[str, Any]) -> None:
        schema["enum"] = list(names())

    return extra


TOOL_NAMES: tuple[str, ...] = ("cw_probe", "tap_tester")
"""The tool calibrations a job may name: the built-in ones of ``backend/robot/tools/``.

A copy of ``backend.robot.tool.BUILTIN_TOOLS``, which the robot package's face does not
export (tests/security/test_job_paths.py keeps the two equal); the worker passes the name to
``load_tool_calibration``, which maps a built-in name to its file there.
"""


def _tools() -> tuple[str, ...]:
    return TOOL_NAMES


ToolName = Annotated[
    str,
    StringConstraints(min_length=1, max_length=64),
    registered("tool", _tools),
    Field(
        description="A built-in tool calibration (backend/robot/tools/).",
        json_schema_extra=enum_schema(_tools),
    ),
]
"""A tool calibration by its registered name (``cw_probe``, ``tap_tester``)."""


def read_plan_document(
    session: Session, store: ArtifactStore, *, plan_id: str
) -> tuple[dict[str, Any], str]:
    """The plan.json document of the stored plan ``plan_id`` and the row's id.

    The bytes come from the artifact store by the row's ``plan_digest``.

    Raises:
        RecordNotFoundError: No plan has this id.
        JobError: The plan's artifact is missing or is not a JSON object.
    """
    row = crud.get_plan(session, plan_id=plan_id)
    try:
        data = store.read_bytes(row.plan_digest)
    except StorageError:  # its messages may name the store's directory: keep that server-side
        raise JobError(f"plan {row.id}: its plan.json artifact is not in the store") from None
    try:
        doc = json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise JobError(f"plan {row.id}: its plan.json artifact is not JSON") from None
    if not isinstance(doc, dict):
        raise JobError(f"plan {row.id}: its plan.json artifact is not a JSON object")
    return doc, row.id
