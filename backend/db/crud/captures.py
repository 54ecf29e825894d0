"""RGB-D captures."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from datetime import datetime
from typing import Any

import sqlalchemy as sa
from numpy.typing import ArrayLike
from sqlalchemy.orm import Session

from ..errors import InvalidRecordError
from ..models import Capture, CaptureSource, Part
from ._common import (
    float_list,
    get_or_raise,
    insert,
    intrinsics_json,
    page,
    pose_json,
    require_artifacts,
    resolve_owners,
    where_given,
)


def create_capture(
    session: Session,
    *,
    rgb_digest: str,
    intrinsics: Mapping[str, Any],
    source: CaptureSource | str,
    depth_digest: str | None = None,
    depth_scale_m: float | None = None,
    session_id: str | None = None,
    station_id: str | None = None,
    part_id: str | None = None,
    T_base_camera: ArrayLike | None = None,
    T_base_flange: ArrayLike | None = None,
    joint_positions: Iterable[float] | None = None,
    scene: str | None = None,
    markers: Sequence[Mapping[str, Any]] = (),
    captured_at: datetime | None = None,
) -> Capture:
    """Record one RGB-D shot whose images are already registered artifacts.

    ``session_id`` is taken from the station and ``part_id`` from the session when not given.

    Args:
        rgb_digest: Colour image artifact.
        intrinsics: ``{width, height, fx, fy, cx, cy}`` in [px], optional ``distortion``.
        source: ``"upload"`` or ``"simulator"``.
        depth_digest: 16-bit depth PNG artifact; needs ``depth_scale_m`` [m per unit].
        T_base_camera: Optical camera frame in the base frame, (4, 4) [m].
        T_base_flange: Flange pose in the base frame at capture time, (4, 4) [m].
        joint_positions: Joint angles in [rad], shape (n_joints,).
        scene: Simulator scene name.
        markers: QR codes read from the colour image (see ``Capture.markers``).

    Raises:
        RecordNotFoundError: A referenced row or artifact does not exist.
        RecordConflictError: The given ids contradict each other (station of another session).
        InvalidRecordError: A malformed value.
    """
    try:
        source = CaptureSource(source)
    except ValueError:
        raise InvalidRecordError(
            f"capture source must be one of {[s.value for s in CaptureSource]}, got {source!r}",
            field="source",
        ) from None
    if depth_digest is not None and (depth_scale_m is None or not depth_scale_m > 0):
        raise InvalidRecordError(
            "a depth image needs depth_scale_m > 0 (metres per depth unit)", field="depth_scale_m"
        )
    require_artifacts(session, {"rgb_digest": rgb_digest, "depth_digest": depth_digest})
    session_id, part_id = resolve_owners(
        session, station_id=station_id, session_id=session_id, part_id=part_id
    )
    if part_id is not None:
        get_or_raise(session, Part, part_id, what="part")
    row = Capture(
        session_id=session_id,
        station_id=station_id,
        part_id=part_id,
        rgb_digest=rgb_digest,
        depth_digest=depth_digest,
        depth_scale_m=depth_scale_m,
        intrinsics=intrinsics_json(intrinsics),
        T_base_camera=pose_json(T_base_camera, field="T_base_camera"),
        T_base_flange=pose_json(T_base_flange, field="T_base_flange"),
        joint_positions=float_list(joint_positions, field="joint_positions"),
        source=source,
        scene=scene,
        markers=[dict(m) for m in markers],
    )
    return insert(session, row, captured_at=captured_at)


def get_capture(session: Session, *, capture_id: str) -> Capture:
    """The capture ``capture_id``; raises ``RecordNotFoundError``."""
    return get_or_raise(session, Capture, capture_id, what="capture")


def list_captures(
    session: Session,
    *,
    session_id: str | None = None,
    station_id: str | None = None,
    part_id: str | None = None,
    offset: int = 0,
    limit: int = 100,
) -> tuple[list[Capture], int]:
    """Captures, newest first, filtered by any of session, station and part."""
    stmt = where_given(
        sa.select(Capture),
        (Capture.session_id, session_id),
        (Capture.station_id, station_id),
        (Capture.part_id, part_id),
    ).order_by(Capture.captured_at.desc(), Capture.id)
    return page(session, stmt, offset=offset, limit=limit)
