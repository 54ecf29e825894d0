"""Helpers shared by the CRUD modules: lookups, paging and value checks."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from datetime import datetime
from typing import Any, TypeVar

import numpy as np
import sqlalchemy as sa
from numpy.typing import ArrayLike
from sqlalchemy.orm import InstrumentedAttribute, Session

from ..errors import InvalidRecordError, RecordConflictError, RecordNotFoundError
from ..models import Artifact, Base, InspectionSession, Job, Station

ModelT = TypeVar("ModelT", bound=Base)
SelectT = TypeVar("SelectT", bound="sa.Select[Any]")

MAX_PAGE = 1000
"""Largest ``limit`` a list function accepts."""

_ROTATION_TOL = 1e-6


def get_or_raise(session: Session, model: type[ModelT], key: str, *, what: str) -> ModelT:
    """The row of ``model`` with primary key ``key``, or :class:`RecordNotFoundError`."""
    row = session.get(model, key) if isinstance(key, str) else None
    if row is None:
        raise RecordNotFoundError(f"{what} {key!r} not found", field=f"{what.replace(' ', '_')}_id")
    return row


def page(
    session: Session, stmt: sa.Select[ModelT], *, offset: int, limit: int
) -> tuple[list[ModelT], int]:
    """Run ``stmt`` for one page and count every matching row.

    Returns:
        ``(items, count)``: at most ``limit`` rows from ``offset``, and the total.
    """
    if offset < 0:
        raise InvalidRecordError(f"offset must be >= 0, got {offset}", field="offset")
    if not 1 <= limit <= MAX_PAGE:
        raise InvalidRecordError(f"limit must be in [1, {MAX_PAGE}], got {limit}", field="limit")
    count = session.scalar(sa.select(sa.func.count()).select_from(stmt.order_by(None).subquery()))
    items = list(session.scalars(stmt.offset(offset).limit(limit)))
    return items, int(count or 0)


def where_given(stmt: SelectT, *filters: tuple[InstrumentedAttribute[Any], object]) -> SelectT:
    """``stmt`` narrowed to ``column == value`` for each filter whose value is not ``None``.

    Args:
        stmt: A select statement.
        filters: ``(column, value)`` pairs, e.g. ``(Scan.part_id, part_id)``; a ``None``
            value leaves its column unfiltered.
    """
    for column, value in filters:
        if value is not None:
            stmt = stmt.where(column == value)
    return stmt


def like_pattern(text: str) -> str:
    """A ``LIKE ... ESCAPE '\\'`` pattern matching ``text`` as a literal substring."""
    escaped = text.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_")
    return f"%{escaped}%"


def require_artifacts(session: Session, digests: Mapping[str, str | None]) -> None:
    """Check that every non-``None`` digest is a registered artifact.

    Args:
        digests: Field name → digest, e.g. ``{"rgb_digest": "ab12..."}``.

    Raises:
        RecordNotFoundError: A digest is not in the artifacts table (register it first).
    """
    wanted = {d for d in digests.values() if d is not None}
    if not wanted:
        return
    found = set(session.scalars(sa.select(Artifact.digest).where(Artifact.digest.in_(wanted))))
    for field, digest in digests.items():
        if digest is not None and digest not in found:
            raise RecordNotFoundError(
                f"artifact {digest!r} is not registered; store and register it first",
                field=field,
            )


def require_job(session: Session, job_id: str | None) -> None:
    if job_id is not None:
        get_or_raise(session, Job, job_id, what="job")


def pose_json(T: ArrayLike | None, *, field: str) -> list[list[float]] | None:
    """Validate a rigid transform and return it as nested lists for a JSON column.

    Args:
        T: Homogeneous transform, shape (4, 4), metres; ``None`` passes through.
        field: Name reported in the error.

    Raises:
        InvalidRecordError: Wrong shape, non-finite values, last row not ``[0, 0, 0, 1]``, or a
            rotation block that is not orthonormal with determinant +1 (tolerance 1e-6).
    """
    if T is None:
        return None
    try:
        M = np.asarray(T, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidRecordError(
            f"{field} must be a 4×4 numeric matrix: {exc}", field=field
        ) from exc
    if M.shape != (4, 4):
        raise InvalidRecordError(f"{field} must have shape (4, 4), got {M.shape}", field=field)
    if not np.all(np.isfinite(M)):
        raise InvalidRecordError(f"{field} must be finite", field=field)
    if not np.allclose(M[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
        raise InvalidRecordError(f"{field} last row must be [0, 0, 0, 1], got {M[3]}", field=field)
    R = M[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=_ROTATION_TOL) or np.linalg.det(R) < 0:
        raise InvalidRecordError(
            f"{field} rotation block must be orthonormal with determinant +1", field=field
        )
    return [[float(v) for v in row] for row in M]


def float_list(values: Iterable[float] | None, *, field: str) -> list[float] | None:
    """A 1-D list of finite floats (joint angles [rad] ...), or ``None``."""
    if values is None:
        return None
    try:
        arr = np.asarray(list(values), dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidRecordError(f"{field} must be a list of numbers: {exc}", field=field) from exc
    if arr.ndim != 1 or not np.all(np.isfinite(arr)):
        raise InvalidRecordError(f"{field} must be a flat list of finite numbers", field=field)
    return [float(v) for v in arr]


INTRINSICS_KEYS = ("width", "height", "fx", "fy", "cx", "cy")


def intrinsics_json(intrinsics: Mapping[str, Any]) -> dict[str, Any]:
    """Validate pinhole intrinsics ``{width, height, fx, fy, cx, cy[, distortion]}`` [px]."""
    missing = [k for k in INTRINSICS_KEYS if k not in intrinsics]
    if missing:
        raise InvalidRecordError(
            f"intrinsics lack {missing}; required keys are {list(INTRINSICS_KEYS)}",
            field="intrinsics",
        )
    out: dict[str, Any] = dict(intrinsics)
    for key in INTRINSICS_KEYS:
        value = intrinsics[key]
        if not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
            raise InvalidRecordError(
                f"intrinsics.{key} must be a positive finite number, got {value!r}",
                field=f"intrinsics.{key}",
            )
        out[key] = int(value) if key in ("width", "height") else float(value)
    if "distortion" in intrinsics:
        out["distortion"] = float_list(
            _as_seq(intrinsics["distortion"]), field="intrinsics.distortion"
        )
    return out


def _as_seq(value: Any) -> Sequence[float]:
    if isinstance(value, str | bytes) or not isinstance(value, Sequence | np.ndarray):
        raise InvalidRecordError(
            "intrinsics.distortion must be a list", field="intrinsics.distortion"
        )
    return list(value)


def same_or_conflict(
    given: str | None, derived: str | None, *, field: str, source: str
) -> str | None:
    """Reconcile an id the caller gave with one derived from a parent row."""
    if given is not None and derived is not None and given != derived:
        raise RecordConflictError(
            f"{field} {given!r} contradicts {source}, which belongs to {derived!r}", field=field
        )
    return given if given is not None else derived


def resolve_owners(
    session: Session,
    *,
    station_id: str | None = None,
    session_id: str | None = None,
    part_id: str | None = None,
) -> tuple[str | None, str | None]:
    """``(session_id, part_id)`` reconciled with those the station and session rows imply.

    Raises:
        RecordNotFoundError: The station or session does not exist.
        RecordConflictError: A given id contradicts the one its parent row carries.
    """
    if station_id is not None:
        station = get_or_raise(session, Station, station_id, what="station")
        session_id = same_or_conflict(
            session_id, station.session_id, field="session_id", source=f"station {station_id}"
        )
    if session_id is not None:
        insp = get_or_raise(session, InspectionSession, session_id, what="session")
        part_id = same_or_conflict(
            part_id, insp.part_id, field="part_id", source=f"session {session_id}"
        )
    return session_id, part_id


def insert(session: Session, row: ModelT, **times: datetime | None) -> ModelT:
    """Add ``row`` and flush it.

    Args:
        times: Explicit values of time columns (``created_at=...``, ``captured_at=...``);
            ``None`` keeps the column's default (now).
    """
    for column, value in times.items():
        if value is not None:
            setattr(row, column, value)
    session.add(row)
    session.flush()
    return row
