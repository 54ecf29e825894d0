"""The ``tap`` job end to end on SQLite: a planned tap grid tapped in the MuJoCo cell, its maps
stored as artifacts and the robot state streamed; a UT-probe plan fails before the cell moves."""

from __future__ import annotations

import copy
import io
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import backend.jobs.kinds_tap  # noqa: F401  (registers the kind)
from backend.core.transforms import transform_points
from backend.db.models import Job, JobState
from backend.jobs import lifecycle, submit
from backend.jobs.runner import run_claimed
from backend.storage import ArtifactStore
from bench.station_plan import plan_station_roi
from sim.scene import load_scene

from ..control.test_scan_job import Collect, store_plan
from ..databases import migrated_factory
from .support import fast_settings

pytestmark = pytest.mark.slow

SCENE, STATION = "hull_section", 1


@pytest.fixture(scope="module")
def tap_plan() -> dict[str, Any]:
    """A small tap grid (about 0.1 × 0.06 m) at the 2 mm back-drilled square."""
    scene = load_scene(SCENE)
    T_base_part = np.linalg.inv(np.asarray(scene.stations[STATION].pose.matrix()))
    c = transform_points(T_base_part, np.array([[5.0, 1.6, -0.80]]))[0]
    return plan_station_roi(
        SCENE, STATION, (0.1, 0.06), look_at=c, tool="tap_tester", spacing_m=0.05, step_m=0.02
    ).plan


def _run(tmp_path: Path, doc: dict[str, Any]) -> tuple[Job, Collect, ArtifactStore]:
    url = f"sqlite:///{tmp_path / 'jobs.db'}"
    factory = migrated_factory(url)
    store = ArtifactStore(tmp_path / "artifacts")
    settings = fast_settings(tmp_path, url, job_timeout_s=300.0)
    params = {"scene": SCENE, "station": STATION, "plan_id": store_plan(factory, store, doc)}
    with factory() as s:
        job_id = submit(s, kind="tap", params=params).id
    claim = lifecycle.claim(factory, job_id=job_id, worker_id="test")
    assert claim is not None
    events = Collect()
    run_claimed(claim, settings=settings, session_factory=factory, store=store, events=events)
    with factory() as s:
        row = s.get(Job, job_id)
        assert row is not None
        s.expunge(row)
    return row, events, store


def test_tap_job_stores_the_maps_and_streams_state(
    tmp_path: Path, tap_plan: dict[str, Any]
) -> None:
    job, events, store = _run(tmp_path, tap_plan)
    assert job.state == JobState.succeeded, job.error
    res = job.result
    n = len(tap_plan["waypoints"])
    assert res["summary"]["n_taps"] == n and res["summary"]["completed"]
    with np.load(io.BytesIO(store.read_bytes(res["artifacts"]["taps.npz"]))) as z:
        assert z["p"].shape == (n, 3) and z["q_smoothed"].shape == (n,)
    assert {"indications.json", "summary.json", "tap_q.png"} <= set(res["artifacts"])
    assert any(e.get("topic") == "robot.state" for e in events.events)


def test_a_ut_probe_plan_fails_the_tap_job(tmp_path: Path, tap_plan: dict[str, Any]) -> None:
    doc = copy.deepcopy(tap_plan)
    doc["options"]["tool"] = "cw_probe"
    job, events, _ = _run(tmp_path, doc)
    assert job.state == JobState.failed
    assert "made for the tool 'cw_probe', not the tap tester" in str(job.error)
    assert not any(e.get("topic") == "robot.state" for e in events.events)
