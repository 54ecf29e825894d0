"""The ``scan`` job end to end on SQLite: rows, artifacts, live state, protective stop."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from sqlalchemy.orm import Session, sessionmaker

import backend.jobs.kinds_scan  # noqa: F401  (registers the kind)
from backend.db import crud
from backend.db.models import Job, JobState
from backend.db.models.scan import ScanState
from backend.jobs import lifecycle, submit
from backend.jobs.events import Event
from backend.jobs.runner import run_claimed
from backend.storage import ArtifactStore
from sim.cell import build_cell
from sim.truth_plan import truth_raster_plan

from ..databases import migrated_factory
from ..jobs.support import fast_settings


class Collect:
    """An EventPublisher that keeps every event."""

    def __init__(self) -> None:
        self.events: list[Event] = []

    def publish(self, event: Event) -> None:
        self.events.append(event)


@pytest.fixture(scope="module")
def plan_doc() -> dict[str, Any]:
    cell = build_cell("cfrp_plate", 0)
    doc: dict[str, Any] = truth_raster_plan(
        cell, center_part=[-0.3, -0.1, 0.0], size_m=(0.06, 0.02), spacing_m=0.02
    )
    return doc


def store_plan(factory: sessionmaker[Session], store: ArtifactStore, doc: dict[str, Any]) -> str:
    """A plan row whose plan.json is ``doc`` (as the ``plan`` job leaves one); its id."""
    intrinsics = {"width": 64, "height": 48, "fx": 50.0, "fy": 50.0, "cx": 32.0, "cy": 24.0}
    with factory() as s:
        rgb = store.put_bytes(b"a stand-in colour image")
        crud.register_artifact(s, info=rgb, media_type="image/png")
        capture = crud.create_capture(
            s, rgb_digest=rgb.digest, intrinsics=intrinsics, source="simulator"
        )
        info = store.put_bytes(json.dumps(doc).encode())
        crud.register_artifact(s, info=info, media_type="application/json")
        plan = crud.create_plan(
            s, capture_id=capture.id, plan_digest=info.digest, n_waypoints=len(doc["waypoints"])
        )
        s.commit()
        return plan.id


def _run(
    tmp_path: Path, params: dict[str, Any], doc: dict[str, Any] | None = None
) -> tuple[Job, Collect, Any, ArtifactStore, float]:
    """Run a ``scan`` job; with ``doc``, ``params`` get the id of a plan row storing it."""
    url = f"sqlite:///{tmp_path / 'jobs.db'}"
    factory = migrated_factory(url)
    store = ArtifactStore(tmp_path / "artifacts")
    settings = fast_settings(tmp_path, url, job_timeout_s=300.0)
    if doc is not None:
        params = {**params, "plan_id": store_plan(factory, store, doc)}
    with factory() as s:
        job = submit(s, kind="scan", params=params)
        job_id = job.id
    claim = lifecycle.claim(factory, job_id=job_id, worker_id="test")
    assert claim is not None
    events = Collect()
    t0 = time.monotonic()
    run_claimed(claim, settings=settings, session_factory=factory, store=store, events=events)
    wall = time.monotonic() - t0
    with factory() as s:
        row = s.get(Job, job_id)
        assert row is not None
        s.expunge(row)
    return row, events, factory, store, wall


def test_scan_job_persists_results_and_streams_state(
    tmp_path: Path, plan_doc: dict[str, Any]
) -> None:
    job, events, factory, store, _wall = _run(
        tmp_path, {"scene": "cfrp_plate", "station": 0, "speed": 0.03}, plan_doc
    )
    assert job.state == JobState.succeeded, job.error
    res = job.result
    states = [e for e in events.events if e.get("topic") == "robot.state"]
    span = states[-1]["time"] - states[0]["time"]
    gaps = np.diff([e["time"] for e in states])
    # ≥ 20 Hz while the robot moves: the median interval (robust to a stall of the
    # shared test machine's scheduler) is at most 50 ms.
    assert span > 0.5 and float(np.median(gaps)) <= 0.05
    d = states[-1]["data"]
    assert len(d["q"]) == 6 and len(d["T_base_tcp"]) == 4 and "force_n" in d
    stages = {e.get("stage") for e in events.events if e["type"] == "progress"}
    assert {"couple", "scan", "storing"} <= stages
    with factory() as s:
        scan = crud.get_scan(s, scan_id=res["scan_id"])
        assert scan.state == ScanState.completed and scan.telemetry_digest
        assert scan.plan_id == job.params["plan_id"]  # the scan row links the plan it ran
        kinds = {c.kind.value for c in crud.list_cscans(s, scan_id=scan.id)}
        assert {"amplitude", "tof", "friction"} <= kinds
        twin = crud.get_twin(s, twin_id=res["twin_id"])
        assert twin.ply_digest and twin.glb_digest
    with store.open(res["artifacts"]["summary.json"]) as f:
        summary = json.loads(f.read())
    assert summary["completed"] and abs(summary["force_mean_n"] - 50.0) < 1.0


def test_force_spike_fails_the_job_and_keeps_the_data(
    tmp_path: Path, plan_doc: dict[str, Any]
) -> None:
    job, _, factory, _, _ = _run(
        tmp_path, {"scene": "cfrp_plate", "faults": {"force_spike": [3.5, 0.05, 200.0]}}, plan_doc
    )
    assert job.state == JobState.failed
    assert job.error is not None and "over_force" in job.error
    with factory() as s:
        scans, n = crud.list_scans(s)
        assert n == 1
        scan = scans[0]
        assert scan.state == ScanState.aborted and scan.telemetry_digest is not None
        assert scan.summary["stops"][0]["reason"] == "over_force"


def test_an_unknown_plan_id_fails_the_job_before_the_cell_moves(tmp_path: Path) -> None:
    job, events, factory, _, _ = _run(tmp_path, {"scene": "cfrp_plate", "plan_id": "0" * 32})
    assert job.state == JobState.failed
    assert job.error is not None and "0" * 32 in job.error and "not found" in job.error
    assert not [e for e in events.events if e.get("topic") == "robot.state"]
    with factory() as s:
        assert crud.list_scans(s)[1] == 0


def _npz_image(store: ArtifactStore, digest: str) -> Any:
    import io

    with np.load(io.BytesIO(store.read_bytes(digest))) as z:
        return np.where(z["count"] > 0, z["image"], np.nan)


def test_regate_remakes_the_maps_from_the_stored_ascans(
    tmp_path: Path, plan_doc: dict[str, Any]
) -> None:
    """A ``regate`` with another material rescales only the thickness map (thickness is
    v·Δt/2 from unchanged gate times); the scan's own maps stay as they were."""
    from typing import get_args

    from backend.jobs.kinds_ndt import MaterialName  # (importing it registers the kind)
    from backend.ndt import MATERIALS

    assert set(get_args(MaterialName)) == set(MATERIALS)  # a job may name every material

    job, _, factory, store, _ = _run(tmp_path, {"scene": "cfrp_plate", "speed": 0.03}, plan_doc)
    assert job.state == JobState.succeeded, job.error
    scan_id = job.result["scan_id"]
    with factory() as s:
        before = {c.kind.value: c for c in crud.list_cscans(s, scan_id=scan_id)}
    assert "thickness" in before  # the scene's part is CFRP: the scan recorded its material
    with factory() as s:
        regate_id = submit(s, kind="regate", params={"scan_id": scan_id, "material": "GFRP"}).id
    claim = lifecycle.claim(factory, job_id=regate_id, worker_id="test")
    assert claim is not None
    settings = fast_settings(tmp_path, f"sqlite:///{tmp_path / 'jobs.db'}")
    run_claimed(claim, settings=settings, session_factory=factory, store=store, events=Collect())
    with factory() as s:
        row = s.get(Job, regate_id)
        assert row is not None and row.state == JobState.succeeded, row.error if row else None
        result = dict(row.result or {})
        new = [c for c in crud.list_cscans(s, scan_id=scan_id) if c.id in result["cscan_ids"]]
    assert {c.kind.value for c in new} == {"amplitude", "tof", "thickness"}
    assert all(c.meta["source"] == "regate" for c in new)
    by_kind = {c.kind.value: c for c in new}
    t0 = _npz_image(store, before["thickness"].grid_digest)
    t1 = _npz_image(store, by_kind["thickness"].grid_digest)
    np.testing.assert_allclose(t1, t0 * 2700.0 / 2950.0, rtol=1e-9, equal_nan=True)
    a0 = _npz_image(store, before["amplitude"].grid_digest)
    a1 = _npz_image(store, by_kind["amplitude"].grid_digest)
    np.testing.assert_array_equal(a1, a0)
