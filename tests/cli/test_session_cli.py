"""`hullscan session ...` against a live server: sessions, stations, captures, stitch, errors.

The server is the one of tests/api/test_jobs_api.py (uvicorn in a thread, inline job backend
with worker processes, SQLite in tmp); the captures come from the simulated hull_section cell.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from typer.testing import CliRunner, Result

from backend.cli.main import app
from backend.core.transforms import invert_T
from backend.stitching.pose_graph import LEVER_M
from tests.api.test_jobs_api import _free_port, _wait_final
from tests.api.test_jobs_api import api as api  # the live server fixture, reused

CODE = "hullscan:hull_section:M2"  # imaged face-on from stations 0 and 1
CODE_SIZE_M = 0.12121212  # 25 modules of a 0.16 m label with its 4-module quiet zone
UNKNOWN = "0" * 32
WORK_POINT = np.array([LEVER_M, 0.0, 0.0, 1.0])


def _run(api: str, *args: str) -> Result:
    return CliRunner().invoke(app, ["session", *args, "--api", api])


def _ok(api: str, *args: str) -> str:
    res = _run(api, *args)
    assert res.exit_code == 0, res.output
    return res.stdout.strip()


@pytest.fixture(scope="module")
def captures(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """Capture folders: station 0's work area, and M2 face-on from stations 0 and 1."""
    from sim.capture import REALISTIC, capture_marker, capture_station, write_capture
    from sim.scene import load_scene
    from sim.world import build_world

    world = build_world(load_scene("hull_section"))
    root = tmp_path_factory.mktemp("captures")
    dirs = {"work0": write_capture(capture_station(world, 0), root / "work0")}
    for k in (0, 1):
        shot = capture_marker(world, k, CODE, seed=k, errors=REALISTIC)
        dirs[f"m{k}"] = write_capture(shot, root / f"m{k}")
    return {"world": world, **dirs}


def test_create_list_show_add_station_and_finish(api: str) -> None:
    with httpx.Client(base_url=api) as c:
        r = c.post("/api/v1/parts", json={"name": "Session CLI hull"})
        assert r.status_code == 201, r.text
        part_id = r.json()["id"]
    sid = _ok(api, "create", "--part-id", part_id, "--operator", "Ada", "--notes", "port side")
    other = _ok(api, "create")
    assert len(sid) == 32 and sid != other

    listed = json.loads(_ok(api, "list", "--part-id", part_id, "--json"))
    assert listed["count"] == 1 and listed["data"][0]["id"] == sid
    assert listed["data"][0]["operator"] == "Ada" and listed["data"][0]["notes"] == "port side"
    everything = json.loads(_ok(api, "list", "--json"))
    assert {sid, other} <= {s["id"] for s in everything["data"]}
    table = _ok(api, "list", "--part-id", part_id).splitlines()
    assert table[0].split() == ["id", "started", "finished", "operator", "part", "notes"]
    row = re.split(r"\s{2,}", table[1])
    assert row[0] == sid and row[2:] == ["open", "Ada", part_id, "port side"]
    assert re.fullmatch(r"\d{4}-\d\d-\d\d \d\d:\d\d:\d\d", row[1]), row
    assert table[-1] == "1 of 1 session(s)" and len(table) == 3

    st0 = _ok(
        api, "add-station", sid, "--index", "0", "--scene", "hull_section", "--sim-station", "0"
    )
    st1 = _ok(api, "add-station", sid)  # the next index
    shown = json.loads(_ok(api, "show", sid, "--json"))
    assert [(s["id"], s["index"]) for s in shown["stations"]] == [(st0, 0), (st1, 1)]
    assert shown["stations"][0]["scene"] == "hull_section"
    assert shown["stations"][0]["sim_station"] == "0" and shown["stations"][1]["scene"] is None
    assert shown["stitch"] is None and shown["part_id"] == part_id
    text = _ok(api, "show", sid)
    assert f"#0  {st0}  (scene hull_section, sim_station 0)" in text and f"#1  {st1}" in text
    assert text.count("T_world_base: not placed yet") == 2 and "not stitched yet" in text
    assert "finished  no (open)" in text

    taken = _run(api, "add-station", sid, "--index", "1")
    assert taken.exit_code == 2 and "HTTP 409" in taken.output and "index" in taken.output

    done = _ok(api, "finish", sid)
    assert done.startswith(f"{sid}: finished at ")
    again = _run(api, "finish", sid)
    assert again.exit_code == 2 and "HTTP 409" in again.output
    assert "already finished" in again.output
    assert "finished  no (open)" not in _ok(api, "show", sid)


def test_unknown_ids_and_bad_input_are_clear_errors(api: str, tmp_path: Path) -> None:
    for args in (
        ["show", UNKNOWN],
        ["add-station", UNKNOWN],
        ["finish", UNKNOWN],
        ["stitch", UNKNOWN, "--code-size", "0.1"],
    ):
        res = _run(api, *args)
        assert res.exit_code == 2, (args, res.output)
        assert f"error: HTTP 404: session '{UNKNOWN}' not found" in res.output, res.output
    with httpx.Client(base_url=api) as c:
        jobs = c.get("/api/v1/jobs", params={"kind": "stitch"}).json()["data"]
    assert all(j["params"]["session_id"] != UNKNOWN for j in jobs)  # refused before submitting

    sid = _ok(api, "create")
    empty = tmp_path / "empty"
    empty.mkdir()
    res = _run(api, "add-capture", sid, "--station", UNKNOWN, "--capture", str(empty))
    assert res.exit_code == 2 and f"cannot read {empty / 'rgb.png'}" in res.output
    assert "rgb.png, depth.png, camera.json" in res.output

    bad = _run(api, "stitch", sid, "--code-size", "0")
    assert bad.exit_code == 2 and "HTTP 422" in bad.output and "code_size_m" in bad.output
    method = _run(api, "stitch", sid, "--code-size", "0.1", "--method", "sift")
    assert method.exit_code == 2 and "sift" in method.output

    down = CliRunner().invoke(app, ["session", "list", "--api", f"http://127.0.0.1:{_free_port()}"])
    assert down.exit_code == 2 and "cannot reach the hullscan API" in down.output


def test_add_capture_checks_the_station_and_stitch_names_the_failure(
    api: str, captures: dict[str, Any]
) -> None:
    sid = _ok(api, "create")
    st0 = _ok(api, "add-station", sid, "--scene", "hull_section", "--sim-station", "0")
    res = _run(api, "add-capture", sid, "--station", UNKNOWN, "--capture", str(captures["work0"]))
    assert res.exit_code == 2 and f"station '{UNKNOWN}' not found" in res.output
    elsewhere = _ok(api, "add-station", _ok(api, "create"))
    res = _run(api, "add-capture", sid, "--station", elsewhere, "--capture", str(captures["m0"]))
    assert res.exit_code == 2 and "HTTP 4" in res.output and "session_id" in res.output

    cap = _run(api, "add-capture", sid, "--station", st0, "--capture", str(captures["work0"]))
    assert cap.exit_code == 0, cap.output
    cap_id = cap.stdout.strip()
    assert f"capture {cap_id}: " in cap.stderr and "code(s) read" in cap.stderr
    with httpx.Client(base_url=api) as c:
        got = c.get(f"/api/v1/sessions/{sid}/captures").json()
    assert [(x["id"], x["station_id"]) for x in got["data"]] == [(cap_id, st0)]

    # One station's capture: no code is seen from two stations, so the job fails.
    res = _run(api, "stitch", sid, "--code-size", str(CODE_SIZE_M), "--wait")
    assert res.exit_code == 1, res.output
    assert "failed" in res.output and "no code is seen from two stations" in res.output
    assert "error: stitch job " in res.output
    assert "not stitched yet" in _ok(api, "show", sid)


def test_stitch_places_two_stations_sharing_a_code(api: str, captures: dict[str, Any]) -> None:
    sid = _ok(api, "create", "--operator", "Ada")
    stations = [_ok(api, "add-station", sid, "--scene", "hull_section") for _ in range(2)]
    for k, st in enumerate(stations):
        _ok(api, "add-capture", sid, "--station", st, "--capture", str(captures[f"m{k}"]))

    job_id = _ok(api, "stitch", sid, "--code-size", str(CODE_SIZE_M), "--no-pose-graph")
    assert len(job_id) == 32
    with httpx.Client(base_url=api) as c:
        job = _wait_final(c, job_id)
    assert job["kind"] == "stitch" and job["state"] == "succeeded", job
    assert job["result"]["optimiser"] == "spanning_tree"
    assert job["params"] == {
        "session_id": sid,
        "code_size_m": CODE_SIZE_M,
        "method": "best",
        "pose_graph": False,
    }

    res = _run(api, "stitch", sid, "--code-size", str(CODE_SIZE_M), "--method", "plane", "--wait")
    assert res.exit_code == 0, res.output
    assert (
        "succeeded" in res.output and "2 station(s) placed, 1 link(s), method plane" in res.output
    )

    shown = json.loads(_ok(api, "show", sid, "--json"))
    assert shown["stitch"]["summary"]["n_placed"] == 2 and shown["stitch"]["job_id"] != job_id
    assert f"stitch: {shown['stitch']['id']} (job {shown['stitch']['job_id']}" in res.output
    T = {s["index"]: np.asarray(s["T_world_base"]) for s in shown["stations"]}
    ref = int(shown["stitch"]["summary"]["reference"])
    world = captures["world"]
    for k, T_world_base in T.items():
        truth = world.T_base_cell(ref) @ invert_T(world.T_base_cell(k))
        # measured (one M2 link, plane): station 1 off by 1.95 mm at the work point and
        # 2.04 mrad; issue 12's acceptance bound for three stations is 3 mm / 3 mrad
        assert np.linalg.norm((T_world_base - truth) @ WORK_POINT) < 0.0025, (k, T_world_base)
        R = T_world_base[:3, :3].T @ truth[:3, :3]
        assert np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)) < 0.0025, (k, T_world_base)
    text = _ok(api, "show", sid)
    assert "not placed" not in text and text.count("T_world_base [m]:") == 2
    assert "stitch: " in text and "reference station" in text
