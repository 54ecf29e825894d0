"""The ``tap`` job end to end on SQLite and PostgreSQL: a planned tap grid tapped in the MuJoCo
cell, its maps stored as artifacts, C-scan rows and layers of the tapped region's twin, shown in
the part's history, and the robot state streamed; a UT-probe plan fails before the cell moves."""

from __future__ import annotations

import copy
import io
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import trimesh

import backend.jobs.kinds_tap  # noqa: F401  (registers the kind)
from backend.core.transforms import transform_points
from backend.db import crud
from backend.db.models import Job, JobState
from backend.jobs import lifecycle, submit
from backend.jobs.runner import run_claimed
from backend.ndt import colormap, colour_range
from backend.storage import ArtifactStore
from bench.station_plan import plan_station_roi
from sim.scene import load_scene

from ..control.test_scan_job import Collect, store_plan
from ..databases import migrated_factory
from .support import fast_settings

pytestmark = pytest.mark.slow

SCENE, STATION = "hull_section", 1
TAP_ON_TWIN_M = 0.0003
"""Largest distance of a tap point from the twin's surface [m]."""


@pytest.fixture(scope="module")
def tap_plan() -> dict[str, Any]:
    """A small tap grid (about 0.1 × 0.06 m) at the 2 mm back-drilled square."""
    scene = load_scene(SCENE)
    T_base_part = np.linalg.inv(np.asarray(scene.stations[STATION].pose.matrix()))
    c = transform_points(T_base_part, np.array([[5.0, 1.6, -0.80]]))[0]
    return plan_station_roi(
        SCENE, STATION, (0.1, 0.06), look_at=c, tool="tap_tester", spacing_m=0.05, step_m=0.02
    ).plan


def _run(
    tmp_path: Path, doc: dict[str, Any], url: str | None = None, part: bool = False
) -> tuple[Job, Collect, ArtifactStore, Any, str | None]:
    url = url or f"sqlite:///{tmp_path / 'jobs.db'}"
    factory = migrated_factory(url)
    store = ArtifactStore(tmp_path / "artifacts")
    settings = fast_settings(tmp_path, url, job_timeout_s=300.0)
    params: dict[str, Any] = {
        "scene": SCENE,
        "station": STATION,
        "plan_id": store_plan(factory, store, doc),
    }
    part_id = None
    if part:
        with factory() as s:
            part_id = crud.create_part(s, name="hull section").id
            s.commit()
        params["part_id"] = part_id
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
    return row, events, store, factory, part_id


def _npz(store: ArtifactStore, digest: str) -> dict[str, Any]:
    with np.load(io.BytesIO(store.read_bytes(digest))) as z:
        return {k: z[k] for k in z.files}


METRICS = {
    "tau": "contact_time",
    "k": "contact_time",
    "E": "tap_energy",
    "E_eps": "tap_energy",
    "q": "tap_modal",
    "q_full": "tap_modal",
}


def test_tap_job_stores_the_maps_and_streams_state(
    tmp_path: Path, db_url: str, tap_plan: dict[str, Any]
) -> None:
    job, events, store, factory, part_id = _run(tmp_path, tap_plan, db_url, part=True)
    assert job.state == JobState.succeeded, job.error
    res = job.result
    n = len(tap_plan["waypoints"])
    assert res["summary"]["n_taps"] == n and res["summary"]["completed"]
    taps = _npz(store, res["artifacts"]["taps.npz"])
    assert taps["p"].shape == (n, 3) and taps["q_smoothed"].shape == (n,)
    assert {"indications.json", "summary.json", "tap_q.png"} <= set(res["artifacts"])
    assert any(e.get("topic") == "robot.state" for e in events.events)

    # one C-scan row per map, of its tap kind, whose grid is the map in taps.npz
    with factory() as s:
        scan = crud.get_scan(s, scan_id=res["scan_id"])
        assert scan.state.value == "completed" and scan.part_id == part_id
        assert scan.telemetry_digest == res["artifacts"]["taps.npz"]
        rows = crud.list_cscans(s, scan_id=scan.id)
        got = {r.meta["metric"]: (r.kind.value, r.grid_digest, r.image_digest) for r in rows}
        history = crud.part_history(s, part_id=part_id)
        twin_row = crud.get_twin(s, twin_id=res["twin_id"])
        ply_digest = twin_row.ply_digest
        assert twin_row.scan_id == scan.id and twin_row.glb_digest is not None
    assert {m: k for m, (k, _, _) in got.items()} == METRICS
    for metric, (_, grid_digest, image_digest) in got.items():
        assert image_digest == res["artifacts"][f"tap_{metric}.png"]
        g = _npz(store, grid_digest)
        np.testing.assert_array_equal(g["image"], taps[f"grid_{metric}"])
        np.testing.assert_array_equal(g["origin_m"], taps["grid_origin_m"])
        assert float(g["cell_m"]) == float(taps["grid_cell_m"]) and int(g["count"].sum()) == n
        # the map frame puts every tap on the cell taps.npz binned it into
        uv = (taps["p"] - g["T_base_map"][:3, 3]) @ g["T_base_map"][:3, :2]
        np.testing.assert_allclose(uv, taps["uv"], atol=1e-9)
    # the part's history lists the scan, its six tap C-scans and the twin
    kinds = [(e.kind, e.detail.get("kind")) for e in history]
    assert any(e.kind == "scan" and e.id == res["scan_id"] for e in history)
    assert sorted(d for k, d in kinds if k == "cscan") == sorted(METRICS.values())
    assert any(e.kind == "twin" and e.id == res["twin_id"] for e in history)

    # the twin of the tapped region: on the taps, with the maps as vertex layers
    mesh = trimesh.load(io.BytesIO(store.read_bytes(ply_digest)), file_type="ply", process=False)
    V = np.asarray(mesh.vertices)
    attrs = mesh.metadata["_ply_raw"]["vertex"]["data"]
    g = _npz(store, got["q"][1])
    _, d_tap, _ = trimesh.proximity.closest_point(mesh, taps["p"])
    print(f"tap to twin: max {d_tap.max() * 1e3:.3f} mm, median {np.median(d_tap) * 1e3:.3f} mm")
    assert d_tap.max() < TAP_ON_TWIN_M, d_tap.max()
    uv = (V - g["T_base_map"][:3, 3]) @ g["T_base_map"][:3, :2]
    ij = np.floor((uv - g["origin_m"]) / g["cell_m"]).astype(int)
    h, w = g["image"].shape
    inside = (ij[:, 0] >= 0) & (ij[:, 0] < w) & (ij[:, 1] >= 0) & (ij[:, 1] < h)
    print(f"twin vertices on the maps: {inside.mean():.4f}")
    assert inside.all()
    # the PLY holds float32 vertices: leave out those within 10 µm of a cell edge
    frac = (uv - g["origin_m"]) / g["cell_m"]
    clear = np.all(np.abs(frac - np.round(frac)) * g["cell_m"] > 1e-5, axis=1)
    print(f"vertices clear of cell edges: {clear.mean():.4f}")
    assert clear.mean() > 0.99, clear.mean()
    inside &= clear
    for metric in METRICS:
        grid = _npz(store, got[metric][1])["image"]
        want = grid[ij[inside, 1], ij[inside, 0]]
        have = np.asarray(attrs[f"tap_{metric}"], dtype=np.float64)[inside]
        np.testing.assert_allclose(have, want, rtol=1e-6, equal_nan=True)
    assert set(res["summary"]["twin"]["layers"]) >= {f"tap_{m}" for m in METRICS}
    assert res["summary"]["twin"]["color_by"] == "tap_q"
    # its colours show q on the q layer's colour range (scanned vertices with a value)
    q = np.asarray(attrs["tap_q"], dtype=np.float64)
    shown = (np.asarray(attrs["scanned"]) > 0.5) & np.isfinite(q)
    assert shown.mean() > 0.99, shown.mean()
    rgb = colormap(q, *colour_range("tap_q", q))
    np.testing.assert_array_equal(np.asarray(mesh.visual.vertex_colors)[shown, :3], rgb[shown])


def test_a_ut_probe_plan_fails_the_tap_job(tmp_path: Path, tap_plan: dict[str, Any]) -> None:
    doc = copy.deepcopy(tap_plan)
    doc["options"]["tool"] = "cw_probe"
    job, events, *_ = _run(tmp_path, doc)
    assert job.state == JobState.failed
    assert "made for the tool 'cw_probe', not the tap tester" in str(job.error)
    assert not any(e.get("topic") == "robot.state" for e in events.events)
