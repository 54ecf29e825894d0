"""A ``scan`` whose worker is killed (``kill -9``) after a completed segment: it waits for the
operator; resumed, it retracts, moves by a checked path and scans only the segments left, and
its one scan result holds every segment's A-scans once; aborted, the recorded data stays.

Real pipeline on the inline backend: ``sim.capture`` → ``plan`` (two bands of the hull joined
by a transfer: two segments) → ``scan``, on SQLite and PostgreSQL.
"""

from __future__ import annotations

import io
import os
import signal
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from backend.control import STAGES, plan_from_dict, segment_starts
from backend.db import crud
from backend.db.models import Job, JobState
from backend.jobs import submit
from backend.jobs.inline import InlineBackend
from backend.jobs.kinds import load_kinds
from backend.jobs.references import read_plan_document
from backend.jobs.service import decide_interrupted
from backend.robot import UR10E
from backend.storage import ArtifactStore
from tests.databases import migrated_factory

from .support import fast_settings, load, wait_for, wait_state

load_kinds()
pytestmark = pytest.mark.slow
FINAL = {"succeeded", "failed", "cancelled"}
BANDS = [
    [[520, 250], [660, 250], [660, 290], [520, 290]],
    [[520, 350], [660, 350], [660, 390], [520, 390]],
]
RETRACT, APPROACH, COUPLE, SCAN = (
    STAGES.index(s) for s in ("retract", "approach", "couple", "scan")
)


@pytest.fixture
def pool(db_url: str, tmp_path: Path) -> Iterator[InlineBackend]:
    """One inline worker process on the test database."""
    factory = migrated_factory(db_url)
    settings = fast_settings(tmp_path, db_url, job_workers=1, job_timeout_s=300.0)
    backend = InlineBackend(settings=settings, session_factory=factory)
    backend.start()
    try:
        yield backend
    finally:
        backend.stop()
        factory.kw["bind"].dispose()


def _run(pool: InlineBackend, kind: str, params: dict[str, Any]) -> Job:
    with pool.session_factory() as s:
        job_id = submit(s, kind=kind, params=params, max_attempts=1).id
    pool.enqueue(job_id)
    return wait_state(pool.session_factory, job_id, FINAL, 120)


def _checkpoint(job: Job) -> dict[str, Any]:
    cp: dict[str, Any] = (job.result or {}).get("checkpoint") or {}
    return cp


def _interrupted_scan(pool: InlineBackend) -> tuple[str, str, dict[str, Any]]:
    """Capture, plan, start the scan, kill its worker once segment 0 is stored."""
    cap = _run(pool, "sim.capture", {"scene": "hull_section", "station": 0})
    assert cap.state == JobState.succeeded, cap.error
    plan = _run(pool, "plan", {"capture_id": cap.result["capture_id"], "roi": {"polygons": BANDS}})
    assert plan.state == JobState.succeeded, plan.error
    assert plan.result["n_transfers"] >= 1
    plan_id = plan.result["plan_id"]
    factory = pool.session_factory
    with factory() as s:
        scan_id = submit(
            s, kind="scan", params={"scene": "hull_section", "plan_id": plan_id}, max_attempts=1
        ).id
    pool.enqueue(scan_id)
    running = wait_for(
        lambda: j if _checkpoint(j := load(factory, scan_id)).get("segments_done") else None,
        120,
        "the first segment's checkpoint",
        poll=0.02,
    )
    assert running.state == JobState.running
    assert running.worker_id is not None
    os.kill(int(running.worker_id.split(":")[2]), signal.SIGKILL)
    stopped = wait_state(factory, scan_id, {"interrupted"}, pool.settings.heartbeat_timeout_s + 10)
    assert "retracts first" in (stopped.message or "")
    cp = _checkpoint(stopped)
    assert cp["segments_done"] == 1 and len(cp["parts"]) == 1
    return scan_id, plan_id, cp


def _npz(pool: InlineBackend, digest: str) -> dict[str, np.ndarray]:
    with np.load(io.BytesIO(ArtifactStore.from_settings(pool.settings).read_bytes(digest))) as z:
        return {k: z[k] for k in z.files}


def test_a_resumed_scan_retracts_and_scans_only_the_segments_left(pool: InlineBackend) -> None:
    factory = pool.session_factory
    job_id, plan_id, cp = _interrupted_scan(pool)
    with factory() as s:
        doc, _ = read_plan_document(s, ArtifactStore.from_settings(pool.settings), plan_id=plan_id)
    plan = plan_from_dict(doc)
    starts = segment_starts(plan, lift_gap_m=0.03)
    b = starts[1]
    assert cp["next_waypoint"] == b
    part = _npz(pool, cp["parts"][0])
    assert part["waypoint"].max() == b - 1 and part["ascan_waypoint"].max() < b
    with factory() as s:
        decide_interrupted(s, job_id=job_id, resume=True, by="alice")
    pool.enqueue(job_id)
    done = wait_state(factory, job_id, FINAL, 120)
    assert done.state == JobState.succeeded and done.attempts == 2, done.error
    (resumed,) = done.result["resumed"]
    assert resumed["segment"] == 1 and resumed["waypoint"] == b
    assert resumed["lift_m"] > 0.015  # it stood on the part: lifted the whole standoff
    tel = _npz(pool, done.result["artifacts"]["telemetry.npz"])
    asc = _npz(pool, done.result["artifacts"]["ascans.npz"])
    n0 = resumed["rows_before"]
    assert n0 == len(part["t"])
    # the completed segment's rows are kept as recorded, then the resumed attempt's
    np.testing.assert_array_equal(tel["q"][:n0], part["q"])
    assert np.all(np.diff(tel["t"]) > 0)
    new = slice(n0, None)
    # it starts where the robot was last recorded, retracts first, then moves, then couples
    np.testing.assert_allclose(tel["q"][n0], cp["robot"]["q"], atol=2e-3)
    stages = tel["stage"][new]
    first_move = int(np.argmax(stages != RETRACT))
    assert first_move > 0 and stages[first_move] == APPROACH
    assert np.all(np.isin(stages[: int(np.argmax(stages == COUPLE))], [RETRACT, APPROACH]))
    assert tel["waypoint"][new].min() >= b  # nothing before segment 1 is scanned again
    # no teleport: every period within the joint speed limits
    q, dt = tel["q"][new], np.diff(tel["t"][new])
    assert np.all(np.abs(np.diff(q, axis=0)) <= UR10E.v_max * dt[:, None] * 1.001 + 1e-9)
    # one result: segment 0's A-scans exactly as stored, then only segment 1's, none twice
    m0 = len(part["ascan_t"])
    np.testing.assert_array_equal(asc["t"][:m0], part["ascan_t"])
    np.testing.assert_array_equal(asc["samples"][:m0], part["ascan_samples"])
    assert np.all(asc["waypoint"][m0:] >= b) and np.all(np.diff(asc["t"]) > 0)
    # none lost: every waypoint swept in contact has A-scans
    swept = set(range(1, len(plan))) - set(starts)
    assert swept <= set(asc["waypoint"].tolist())
    with factory() as s:
        scan = crud.get_scan(s, scan_id=done.result["scan_id"])
        assert scan.summary["coverage_fraction"] is not None


def test_an_aborted_scan_keeps_its_recorded_data(pool: InlineBackend) -> None:
    factory = pool.session_factory
    job_id, _, cp = _interrupted_scan(pool)
    with factory() as s:
        decided = decide_interrupted(s, job_id=job_id, resume=False, by="alice")
    assert decided.state == JobState.failed and "aborted by alice" in (decided.error or "")
    kept = _checkpoint(load(factory, job_id))
    assert kept["parts"] == cp["parts"]
    part = _npz(pool, kept["parts"][0])
    assert len(part["t"]) > 0 and len(part["ascan_t"]) > 0
    with factory() as s:
        assert crud.get_artifact(s, digest=kept["parts"][0]).media_type == "application/x-npz"
