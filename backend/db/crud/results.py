"""Plans, scans, C-scans, stitch results and twins: what the jobs produce."""

from __future__ import annotations

from collections.abc import Mapping
from datetime import datetime
from typing import Any

import sqlalchemy as sa
from sqlalchemy.orm import Session

from backend.core.clock import utcnow

from ..errors import InvalidRecordError, RecordConflictError
from ..models import (
    Capture,
    CScan,
    CScanKind,
    InspectionSession,
    Plan,
    Scan,
    ScanState,
    StitchResult,
    Twin,
)
from ._common import (
    get_or_raise,
    insert,
    page,
    require_artifacts,
    require_job,
    resolve_owners,
    same_or_conflict,
    where_given,
)

# -- plans ------------------------------------------------------------------------------


def create_plan(
    session: Session,
    *,
    capture_id: str,
    plan_digest: str,
    params: Mapping[str, Any] | None = None,
    n_waypoints: int = 0,
    n_lines: int | None = None,
    path_length_m: float | None = None,
    reachable_fraction: float | None = None,
    estimated_duration_s: float | None = None,
    summary: Mapping[str, Any] | None = None,
    job_id: str | None = None,
    created_at: datetime | None = None,
) -> Plan:
    """Record a raster plan computed on ``capture_id``'s point cloud.

    Raises:
        RecordNotFoundError: No such capture, job or plan artifact.
        InvalidRecordError: Negative counts or a fraction outside [0, 1].
    """
    capture = get_or_raise(session, Capture, capture_id, what="capture")
    require_artifacts(session, {"plan_digest": plan_digest})
    require_job(session, job_id)
    if n_waypoints < 0 or (n_lines is not None and n_lines < 0):
        raise InvalidRecordError("n_waypoints and n_lines must be >= 0", field="n_waypoints")
    if reachable_fraction is not None and not 0.0 <= reachable_fraction <= 1.0:
        raise InvalidRecordError(
            f"reachable_fraction must be in [0, 1], got {reachable_fraction}",
            field="reachable_fraction",
        )
    row = Plan(
        capture_id=capture_id,
        session_id=capture.session_id,
        part_id=capture.part_id,
        job_id=job_id,
        params=dict(params or {}),
        plan_digest=plan_digest,
        n_waypoints=n_waypoints,
        n_lines=n_lines,
        path_length_m=path_length_m,
        reachable_fraction=reachable_fraction,
        estimated_duration_s=estimated_duration_s,
        summary=dict(summary or {}),
    )
    return insert(session, row, created_at=created_at)


def get_plan(session: Session, *, plan_id: str) -> Plan:
    """The plan ``plan_id``; raises ``RecordNotFoundError``."""
    return get_or_raise(session, Plan, plan_id, what="plan")


# -- scans ------------------------------------------------------------------------------


def _scan_state(state: ScanState | str) -> ScanState:
    try:
        return ScanState(state)
    except ValueError:
        raise InvalidRecordError(
            f"scan state must be one of {[s.value for s in ScanState]}, got {state!r}",
            field="state",
        ) from None


def create_scan(
    session: Session,
    *,
    plan_id: str | None = None,
    station_id: str | None = None,
    session_id: str | None = None,
    part_id: str | None = None,
    state: ScanState | str = ScanState.pending,
    summary: Mapping[str, Any] | None = None,
    job_id: str | None = None,
    started_at: datetime | None = None,
) -> Scan:
    """Create a scan row (a plan's execution, or a CSFA run with no plan).

    ``session_id`` and ``part_id`` come from the plan, station or session when not given.

    Raises:
        RecordNotFoundError: A referenced row does not exist.
        RecordConflictError: The plan, station and session disagree.
    """
    if plan_id is not None:
        plan = get_or_raise(session, Plan, plan_id, what="plan")
        session_id = same_or_conflict(
            session_id, plan.session_id, field="session_id", source=f"plan {plan_id}"
        )
        part_id = same_or_conflict(part_id, plan.part_id, field="part_id", source=f"plan {plan_id}")
    session_id, part_id = resolve_owners(
        session, station_id=station_id, session_id=session_id, part_id=part_id
    )
    require_job(session, job_id)
    st = _scan_state(state)
    row = Scan(
        plan_id=plan_id,
        station_id=station_id,
        session_id=session_id,
        part_id=part_id,
        job_id=job_id,
        state=st,
        summary=dict(summary or {}),
        started_at=started_at or (utcnow() if st is not ScanState.pending else None),
    )
    return insert(session, row)


def get_scan(session: Session, *, scan_id: str) -> Scan:
    """The scan ``scan_id``; raises ``RecordNotFoundError``."""
    return get_or_raise(session, Scan, scan_id, what="scan")


def update_scan(
    session: Session,
    *,
    scan_id: str,
    state: ScanState | str | None = None,
    telemetry_digest: str | None = None,
    summary_digest: str | None = None,
    summary: Mapping[str, Any] | None = None,
) -> Scan:
    """Advance a scan: new state, telemetry/summary artifacts, summary values (merged).

    Entering ``running`` stamps ``started_at``; entering a finished state stamps
    ``finished_at``.

    Raises:
        RecordConflictError: The scan already finished and a different state is asked for.
    """
    row = get_scan(session, scan_id=scan_id)
    require_artifacts(
        session, {"telemetry_digest": telemetry_digest, "summary_digest": summary_digest}
    )
    if state is not None:
        new = _scan_state(state)
        if row.state.finished and new != row.state:
            raise RecordConflictError(
                f"scan {scan_id} already {row.state.value}; it cannot become {new.value}",
                field="state",
            )
        if new is ScanState.running and row.started_at is None:
            row.started_at = utcnow()
        if new.finished and row.finished_at is None:
            row.finished_at = utcnow()
            row.started_at = row.started_at or row.finished_at
        row.state = new
    if telemetry_digest is not None:
        row.telemetry_digest = telemetry_digest
    if summary_digest is not None:
        row.summary_digest = summary_digest
    if summary:
        row.summary = {**row.summary, **summary}
    session.flush()
    return row


def list_scans(
    session: Session,
    *,
    session_id: str | None = None,
    part_id: str | None = None,
    plan_id: str | None = None,
    offset: int = 0,
    limit: int = 100,
) -> tuple[list[Scan], int]:
    """Scans, newest first, filtered by any of session, part and plan."""
    stmt = where_given(
        sa.select(Scan),
        (Scan.session_id, session_id),
        (Scan.part_id, part_id),
        (Scan.plan_id, plan_id),
    ).order_by(Scan.created_at.desc(), Scan.id)
    return page(session, stmt, offset=offset, limit=limit)


# -- C-scans ----------------------------------------------------------------------------


def create_cscan(
    session: Session,
    *,
    scan_id: str,
    kind: CScanKind | str,
    image_digest: str | None = None,
    grid_digest: str | None = None,
    meta: Mapping[str, Any] | None = None,
    created_at: datetime | None = None,
) -> CScan:
    """Record a C-scan map of a scan (needs at least an image or a grid artifact)."""
    scan = get_scan(session, scan_id=scan_id)
    try:
        kind = CScanKind(kind)
    except ValueError:
        raise InvalidRecordError(
            f"C-scan kind must be one of {[k.value for k in CScanKind]}, got {kind!r}",
            field="kind",
        ) from None
    if image_digest is None and grid_digest is None:
        raise InvalidRecordError("a C-scan needs an image_digest or a grid_digest")
    require_artifacts(session, {"image_digest": image_digest, "grid_digest": grid_digest})
    row = CScan(
        scan_id=scan_id,
        session_id=scan.session_id,
        part_id=scan.part_id,
        kind=kind,
        image_digest=image_digest,
        grid_digest=grid_digest,
        meta=dict(meta or {}),
    )
    return insert(session, row, created_at=created_at)


def get_cscan(session: Session, *, cscan_id: str) -> CScan:
    """The C-scan ``cscan_id``; raises ``RecordNotFoundError``."""
    return get_or_raise(session, CScan, cscan_id, what="cscan")


def list_cscans(session: Session, *, scan_id: str) -> list[CScan]:
    """A scan's C-scans, oldest first."""
    get_scan(session, scan_id=scan_id)
    stmt = sa.select(CScan).where(CScan.scan_id == scan_id).order_by(CScan.created_at, CScan.id)
    return list(session.scalars(stmt))


# -- stitch results ---------------------------------------------------------------------


def create_stitch_result(
    session: Session,
    *,
    session_id: str,
    artifact_digest: str,
    summary: Mapping[str, Any] | None = None,
    job_id: str | None = None,
    created_at: datetime | None = None,
) -> StitchResult:
    """Record a stitching run over a session (station poses are set separately)."""
    insp = get_or_raise(session, InspectionSession, session_id, what="session")
    require_artifacts(session, {"artifact_digest": artifact_digest})
    require_job(session, job_id)
    row = StitchResult(
        session_id=session_id,
        part_id=insp.part_id,
        job_id=job_id,
        artifact_digest=artifact_digest,
        summary=dict(summary or {}),
    )
    return insert(session, row, created_at=created_at)


def get_stitch_result(session: Session, *, stitch_id: str) -> StitchResult:
    """The stitch result ``stitch_id``; raises ``RecordNotFoundError``."""
    return get_or_raise(session, StitchResult, stitch_id, what="stitch result")


def latest_stitch_result(session: Session, *, session_id: str) -> StitchResult | None:
    """The newest stitch result of a session, or ``None``."""
    stmt = (
        sa.select(StitchResult)
        .where(StitchResult.session_id == session_id)
        .order_by(StitchResult.created_at.desc(), StitchResult.id.desc())
        .limit(1)
    )
    return session.scalar(stmt)


# -- twins ------------------------------------------------------------------------------


def create_twin(
    session: Session,
    *,
    scan_id: str | None = None,
    session_id: str | None = None,
    ply_digest: str | None = None,
    glb_digest: str | None = None,
    metrics: Mapping[str, Any] | None = None,
    job_id: str | None = None,
    created_at: datetime | None = None,
) -> Twin:
    """Record a reconstructed twin of one scan (``scan_id``) or of a whole session.

    Raises:
        InvalidRecordError: Neither a scan nor a session, or no mesh artifact.
        RecordConflictError: The scan belongs to a different session.
    """
    if scan_id is None and session_id is None:
        raise InvalidRecordError("a twin needs a scan_id or a session_id", field="scan_id")
    if ply_digest is None and glb_digest is None:
        raise InvalidRecordError("a twin needs a ply_digest or a glb_digest", field="ply_digest")
    part_id: str | None = None
    if scan_id is not None:
        scan = get_scan(session, scan_id=scan_id)
        session_id = same_or_conflict(
            session_id, scan.session_id, field="session_id", source=f"scan {scan_id}"
        )
        part_id = scan.part_id
    session_id, part_id = resolve_owners(session, session_id=session_id, part_id=part_id)
    require_artifacts(session, {"ply_digest": ply_digest, "glb_digest": glb_digest})
    require_job(session, job_id)
    row = Twin(
        scan_id=scan_id,
        session_id=session_id,
        part_id=part_id,
        job_id=job_id,
        ply_digest=ply_digest,
        glb_digest=glb_digest,
        metrics=dict(metrics or {}),
    )
    return insert(session, row, created_at=created_at)


def get_twin(session: Session, *, twin_id: str) -> Twin:
    """The twin ``twin_id``; raises ``RecordNotFoundError``."""
    return get_or_raise(session, Twin, twin_id, what="twin")


def list_twins(
    session: Session,
    *,
    part_id: str | None = None,
    session_id: str | None = None,
    offset: int = 0,
    limit: int = 100,
) -> tuple[list[Twin], int]:
    """Twins, newest first, filtered by part and/or session."""
    stmt = where_given(
        sa.select(Twin), (Twin.part_id, part_id), (Twin.session_id, session_id)
    ).order_by(Twin.created_at.desc(), Twin.id)
    return page(session, stmt, offset=offset, limit=limit)
