"""Durable progress of a contact scan: its segments, what each one recorded, and a resume.

A **segment** here is a *contact run*: the waypoints the tool visits between one coupling
onto the surface and the next lift, i.e. waypoint 0 up to the first transfer, then each
transfer's ``before`` up to the next one (for a version-1 plan, the executor's own lifts:
a segment start farther than ``ScanConfig.lift_gap_m`` from the last waypoint). It is the
executor's natural unit of restart: every run begins with a descent from a standoff
configuration the planner checked (the approach's end or a transfer's end), so a resumed
scan can get there by a checked motion and couple exactly as the plan does. It is not the
plan's per-waypoint ``segment`` field, which also changes between raster lines swept in
contact.

When a run's last waypoint is reached the scanner hands a :class:`SegmentCheckpoint` (the
rows and A-scans recorded since the previous one) to its ``on_segment`` callback; the job
stores it (``checkpoint_bytes``) before the scan goes on. A resumed scan
(:class:`ResumeFrom`) starts with a recorder holding every stored part
(:func:`recorder_from_parts`), so its result combines the completed segments with the new
ones: the rows and A-scans recorded after the last checkpoint by the interrupted attempt are
dropped and recorded again, none twice.
"""

from __future__ import annotations

import io
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from backend.core.arrays import F64

from .errors import ControlError
from .plan import ScanPlan
from .recorder import Recorder

MotionFn = Callable[[F64], tuple[F64, F64]]
"""Plans a collision-checked joint path from a configuration (6,) [rad] to the standoff of
the resumed segment: ``(path (K, 6) [rad], times (K,) [s])``."""

_ASCAN_PREFIX = "ascan_"


def segment_starts(plan: ScanPlan, *, lift_gap_m: float) -> list[int]:
    """First waypoint index of every segment (contact run), ascending, starting with 0.

    Args:
        plan: The plan.
        lift_gap_m: The executor's lift threshold for plans without planned transfers [m].
    """
    n = len(plan)
    if n == 0:
        return []
    if plan.transfers is not None:
        return [0, *sorted(b for b in plan.transfers if 0 < b < n)]
    starts = [0]
    for i in range(1, n):
        if plan.segment[i] != plan.segment[i - 1]:
            gap = float(np.linalg.norm(plan.points_base[i] - plan.points_base[i - 1]))
            if gap > lift_gap_m:
                starts.append(i)
    return starts


def standoff_configuration(plan: ScanPlan, first_waypoint: int) -> F64 | None:
    """The checked standoff configuration (6,) [rad] above a segment's first waypoint: the
    approach's end for waypoint 0, the transfer's end otherwise; None when the plan has no
    planned one (version 1)."""
    if plan.transfers is None:
        return None
    if first_waypoint == 0:
        if plan.standoff_m is None or len(plan.approach) == 0:
            return None
        return np.asarray(plan.approach[-1], dtype=np.float64)
    tr = plan.transfers.get(first_waypoint)
    return None if tr is None else np.asarray(tr.path[-1], dtype=np.float64)


def segment_standoff_m(plan: ScanPlan, first_waypoint: int, default_m: float) -> float:
    """Standoff [m] of a segment's planned descent (the transfer's or the approach's)."""
    if plan.transfers is not None and first_waypoint in plan.transfers:
        return float(plan.transfers[first_waypoint].standoff_m)
    return float(plan.standoff_m) if plan.standoff_m is not None else default_m


@dataclass(frozen=True)
class SegmentCheckpoint:
    """A segment the scan completed and what was recorded since the previous checkpoint.

    Attributes:
        segment: Index of the completed segment (into :func:`segment_starts`).
        next_waypoint: First waypoint of the next segment (``len(plan)`` after the last).
        telemetry: The recorder's rows since the previous checkpoint
            (:meth:`Recorder.telemetry` arrays).
        ascans: The A-scans since the previous checkpoint (:meth:`Recorder.ascan_arrays`).
        q: (6,) configuration when the segment's last waypoint was reached [rad].
        t_s: Recorder time then [s].
        force_n: Pressing force then [N].
    """

    segment: int
    next_waypoint: int
    telemetry: dict[str, NDArray[Any]]
    ascans: dict[str, NDArray[Any]]
    q: F64
    t_s: float
    force_n: float


@dataclass(frozen=True)
class ResumeFrom:
    """Where a resumed scan continues.

    Attributes:
        segment: The first incomplete segment.
        first_waypoint: Its first waypoint.
        recorder: The completed segments' recording (:func:`recorder_from_parts`), with
            ``t_offset_s`` set so the new rows follow the old ones in time.
        motion: Plans the checked move from the retracted configuration to the segment's
            standoff configuration (see :data:`MotionFn`); ignored when every segment is
            done (only the retract is made).
    """

    segment: int
    first_waypoint: int
    recorder: Recorder
    motion: MotionFn


def checkpoint_bytes(cp: SegmentCheckpoint) -> bytes:
    """An ``.npz`` of a checkpoint's rows and A-scans (A-scan arrays prefixed ``ascan_``)."""
    arrays: dict[str, NDArray[Any]] = dict(cp.telemetry)
    arrays.update({_ASCAN_PREFIX + k: v for k, v in cp.ascans.items()})
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)  # type: ignore[arg-type]
    return buf.getvalue()


def recorder_from_parts(parts: Sequence[bytes], *, t_offset_s: float = 0.0) -> Recorder:
    """A recorder holding the rows and A-scans of stored checkpoints, in order.

    Raises:
        ControlError: A part is not a checkpoint ``.npz``.
    """
    rec = Recorder(t_offset_s=t_offset_s)
    for k, data in enumerate(parts):
        try:
            with np.load(io.BytesIO(data)) as z:
                arrays = {name: z[name] for name in z.files}
        except (OSError, ValueError) as exc:
            raise ControlError(f"checkpoint part {k} is not a scan checkpoint: {exc}") from None
        tel = {n: v for n, v in arrays.items() if not n.startswith(_ASCAN_PREFIX)}
        asc = {n[len(_ASCAN_PREFIX) :]: v for n, v in arrays.items() if n.startswith(_ASCAN_PREFIX)}
        missing = set(rec.rows) - set(tel)
        if missing:
            raise ControlError(f"checkpoint part {k} lacks telemetry {sorted(missing)}")
        rec.extend(tel, asc)
    return rec
