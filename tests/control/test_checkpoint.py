"""Segments of a plan and the checkpoint parts a resumed scan starts from (no simulator)."""

from __future__ import annotations

import numpy as np
import pytest

from backend.control import (
    ControlError,
    PlannedTransfer,
    Recorder,
    ScanPlan,
    SegmentCheckpoint,
    checkpoint_bytes,
    recorder_from_parts,
    segment_starts,
    standoff_configuration,
)
from backend.hardware import AScan, LaserReading, RobotState


def _plan(n: int, transfers: dict[int, PlannedTransfer] | None, seg: list[int]) -> ScanPlan:
    P = np.column_stack([np.arange(n) * 0.01, np.zeros(n), np.zeros(n)])
    P[np.asarray(seg) >= 1, 1] = 0.1  # the second segment 10 cm away
    N = np.tile([0.0, 0.0, 1.0], (n, 1))
    approach = np.zeros((2, 6))
    approach[1] = 0.1
    return ScanPlan(
        P,
        N,
        np.asarray(seg, dtype=np.int64),
        None,
        None,
        approach,
        np.array([0.0, 1.0]),
        0.02,
        transfers,
    )


def test_segments_are_the_contact_runs_between_transfers() -> None:
    tr = PlannedTransfer(4, 0.02, np.full((2, 6), 0.5), np.array([0.0, 1.0]))
    v2 = _plan(7, {4: tr}, [0, 0, 1, 1, 2, 2, 2])  # line changes in contact do not split
    assert segment_starts(v2, lift_gap_m=0.03) == [0, 4]
    np.testing.assert_array_equal(standoff_configuration(v2, 4), np.full(6, 0.5))
    np.testing.assert_array_equal(standoff_configuration(v2, 0), np.full(6, 0.1))
    v1 = _plan(6, None, [0, 0, 0, 1, 1, 1])
    assert segment_starts(v1, lift_gap_m=0.03) == [0, 3]
    assert standoff_configuration(v1, 3) is None  # nothing checked to go there


def _record(rec: Recorder, k: int, t: float) -> None:
    T = np.eye(4)
    T[0, 3] = k
    s = RobotState(t, np.full(6, k), np.zeros(6), T, np.zeros(6))
    rec.add(
        s,
        LaserReading(np.zeros(3), np.zeros((3, 3))),
        contact=True,
        waypoint=k,
        stage="scan",
        twist=np.zeros(6),
        compute_s=0.0,
    )
    rec.add_ascan(AScan(np.full(8, k), 1e8, 5e6, T), t_s=t, waypoint=k, segment=0)


def test_parts_rebuild_the_recording_once_and_in_order() -> None:
    rec = Recorder()
    parts = []
    mark = (0, 0)
    for seg, ks in enumerate(([0, 1, 2], [3, 4])):
        for k in ks:
            _record(rec, k, 0.1 * k)
        tel, asc = rec.since(*mark)
        mark = (len(rec), len(rec.ascans))
        parts.append(
            checkpoint_bytes(SegmentCheckpoint(seg, ks[-1] + 1, tel, asc, np.zeros(6), 0.0, 0.0))
        )
    back = recorder_from_parts(parts, t_offset_s=10.0)
    np.testing.assert_array_equal(back.telemetry()["waypoint"], [0, 1, 2, 3, 4])
    np.testing.assert_allclose(back.ascan_arrays()["t"], 0.1 * np.arange(5))
    np.testing.assert_array_equal(back.ascan_arrays()["samples"][:, 0], np.arange(5))
    _record(back, 5, 0.0)  # the resumed cell's clock starts at zero: it follows the offset
    assert back.telemetry()["t"][-1] == 10.0 and back.ascan_arrays()["t"][-1] == 10.0
    with pytest.raises(ControlError, match="not a scan checkpoint"):
        recorder_from_parts([b"not an npz"])
