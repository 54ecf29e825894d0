"""The jobs REST API on a live uvicorn server: validation, concurrency, SSE, cancel, CLI."""

from __future__ import annotations

import json
import socket
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import httpx
import pytest
import uvicorn
from fastapi.testclient import TestClient
from starlette.testclient import WebSocketDenialResponse
from typer.testing import CliRunner

from backend.api import create_app
from backend.cli.jobs import app as jobs_cli
from backend.core.settings import Settings
from backend.db.migrate import upgrade

FINAL = {"succeeded", "failed", "cancelled"}


def _settings(tmp: Path, **kw: Any) -> Settings:
    url = f"sqlite:///{tmp / 'api.db'}"
    upgrade(url)
    values: dict[str, Any] = {
        "data_dir": tmp,
        "database_url": url,
        "job_workers": 2,
        "heartbeat_interval_s": 0.2,
        "heartbeat_timeout_s": 2.0,
    }
    values.update(kw)
    return Settings(**values)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


@pytest.fixture(scope="module")
def api(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """Base URL of a live server (inline backend, 2 worker processes, SQLite)."""
    settings = _settings(tmp_path_factory.mktemp("api"))
    port = _free_port()
    server = uvicorn.Server(
        uvicorn.Config(create_app(settings), host="127.0.0.1", port=port, log_level="warning")
    )
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started:
        assert time.monotonic() < deadline, "server did not start"
        time.sleep(0.05)
    yield f"http://127.0.0.1:{port}"
    server.should_exit = True
    thread.join(30)


def _wait_final(client: httpx.Client, job_id: str, timeout: float = 60) -> dict[str, Any]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job: dict[str, Any] = client.get(f"/api/v1/jobs/{job_id}").json()
        if job["state"] in FINAL:
            return job
        time.sleep(0.1)
    raise AssertionError(f"job {job_id} did not finish")


def _sse(client: httpx.Client, job_id: str) -> list[tuple[str, dict[str, Any]]]:
    out: list[tuple[str, dict[str, Any]]] = []
    with client.stream("GET", f"/api/v1/jobs/{job_id}/events", timeout=60) as resp:
        assert resp.status_code == 200
        assert resp.headers["content-type"].startswith("text/event-stream")
        name, data = "", ""
        for line in resp.iter_lines():
            if line.startswith("event:"):
                name = line[6:].strip()
            elif line.startswith("data:"):
                data = line[5:].strip()
            elif line == "" and data:
                out.append((name, json.loads(data)))
                name, data = "", ""
    return out


def test_bad_submissions_are_422_problems_naming_the_field(api: str) -> None:
    with httpx.Client(base_url=api) as c:
        r = c.post("/api/v1/jobs", json={"kind": "no.such", "params": {}})
        assert r.status_code == 422
        assert r.headers["content-type"] == "application/problem+json"
        body = r.json()
        assert body["errors"][0]["loc"] == "kind" and "selftest.sleep" in body["detail"]

        r = c.post("/api/v1/jobs", json={"kind": "selftest.sleep", "params": {"steps": 0}})
        assert r.status_code == 422 and r.json()["errors"][0]["loc"] == "params.steps"

        r = c.post("/api/v1/jobs", json={"params": {}})
        assert r.status_code == 422 and r.json()["errors"][0]["loc"] == "body.kind"

        assert c.get("/api/v1/jobs/" + "0" * 32).status_code == 404
        assert c.get("/api/v1/jobs", params={"state": "sleeping"}).status_code == 422


def test_fifty_concurrent_submissions_each_run_exactly_once(api: str) -> None:
    def post(_: int) -> str:
        with httpx.Client(base_url=api, timeout=60) as c:
            r = c.post(
                "/api/v1/jobs",
                json={"kind": "selftest.sleep", "params": {"seconds": 0, "steps": 1}},
            )
            assert r.status_code == 201, r.text
            job_id: str = r.json()["id"]
            return job_id

    with ThreadPoolExecutor(50) as ex:
        ids = list(ex.map(post, range(50)))
    assert len(set(ids)) == 50
    with httpx.Client(base_url=api, timeout=60) as c:
        jobs = [_wait_final(c, i, 120) for i in ids]
        listed = c.get("/api/v1/jobs", params={"limit": 1000, "state": "succeeded"}).json()
    assert all(j["state"] == "succeeded" for j in jobs)
    # attempts counts claims: 1 everywhere means each job was executed exactly once.
    assert [j["attempts"] for j in jobs] == [1] * 50
    assert all(j["result"]["attempt"] == 1 for j in jobs)
    assert set(ids) <= {j["id"] for j in listed["data"]}


def test_events_stream_over_sse(api: str) -> None:
    with httpx.Client(base_url=api, timeout=60) as c:
        job = c.post(
            "/api/v1/jobs",
            json={
                "kind": "selftest.sleep",
                "params": {"seconds": 1.0, "steps": 5, "telemetry_hz": 30},
            },
        ).json()
        events = _sse(c, job["id"])
        names = [n for n, _ in events]
        assert names[0] == "state" and names[-1] == "state"
        assert events[-1][1]["state"] == "succeeded" and events[-1][1]["result"]["steps"] == 5
        progress = [d["progress"] for n, d in events if n == "progress"]
        assert len(progress) >= 3 and progress == sorted(progress) and progress[-1] == 1.0
        assert sum(n == "telemetry" for n in names) >= 20
        # A late subscriber gets the current (final) state and the stream ends.
        late = _sse(c, job["id"])
        assert [(n, d["state"]) for n, d in late] == [("state", "succeeded")]
        assert c.get("/api/v1/jobs/" + "0" * 32 + "/events").status_code == 404


def test_cancel_and_conflict(api: str) -> None:
    with httpx.Client(base_url=api, timeout=60) as c:
        job = c.post(
            "/api/v1/jobs", json={"kind": "selftest.sleep", "params": {"seconds": 30, "steps": 300}}
        ).json()
        deadline = time.monotonic() + 30
        while c.get(f"/api/v1/jobs/{job['id']}").json()["state"] != "running":
            assert time.monotonic() < deadline
            time.sleep(0.05)
        r = c.post(f"/api/v1/jobs/{job['id']}/cancel")
        assert r.status_code == 200 and r.json()["cancel_requested"]
        assert _wait_final(c, job["id"], 10)["state"] == "cancelled"
        r = c.post(f"/api/v1/jobs/{job['id']}/cancel")
        assert r.status_code == 409 and "already cancelled" in r.json()["detail"]
        for decision in ("resume", "abort"):
            r = c.post(f"/api/v1/jobs/{job['id']}/{decision}")
            assert r.status_code == 409 and "only an interrupted job" in r.json()["detail"]
            assert c.post(f"/api/v1/jobs/{'0' * 32}/{decision}").status_code == 404


def test_kinds_lists_params_schema(api: str) -> None:
    with httpx.Client(base_url=api) as c:
        kinds = c.get("/api/v1/jobs/kinds").json()
    sleep = next(k for k in kinds["data"] if k["name"] == "selftest.sleep")
    assert set(sleep["params_schema"]["properties"]) >= {"seconds", "steps", "fail"}


def test_cli_submit_wait_list_show_cancel(api: str, tmp_path: Path) -> None:
    runner = CliRunner()
    ok = runner.invoke(
        jobs_cli,
        [
            "submit",
            "selftest.sleep",
            "--params",
            '{"seconds": 0.3, "steps": 3}',
            "--wait",
            "--api",
            api,
        ],
    )
    assert ok.exit_code == 0, ok.output
    assert "succeeded" in ok.output
    params = tmp_path / "p.json"
    params.write_text('{"seconds": 0.1, "steps": 2, "fail": true}')
    bad = runner.invoke(
        jobs_cli, ["submit", "selftest.sleep", "--params", f"@{params}", "--wait", "--api", api]
    )
    assert bad.exit_code == 1 and "SelftestError" in bad.output
    invalid = runner.invoke(jobs_cli, ["submit", "selftest.sleep", "--params", "{", "--api", api])
    assert invalid.exit_code == 2 and "not valid JSON" in invalid.output
    listed = runner.invoke(jobs_cli, ["list", "--state", "failed", "--json", "--api", api])
    assert listed.exit_code == 0 and json.loads(listed.output)["count"] >= 1
    job_id = runner.invoke(
        jobs_cli, ["submit", "selftest.sleep", "--params", '{"seconds": 30}', "--api", api]
    ).output.strip()
    shown = runner.invoke(jobs_cli, ["show", job_id, "--json", "--api", api])
    assert json.loads(shown.output)["id"] == job_id
    cancelled = runner.invoke(jobs_cli, ["cancel", job_id, "--api", api])
    assert cancelled.exit_code == 0 and job_id in cancelled.output
    down = runner.invoke(jobs_cli, ["list", "--api", f"http://127.0.0.1:{_free_port()}"])
    assert down.exit_code == 2 and "cannot reach the hullscan API" in down.output


def test_write_auth_and_websocket(tmp_path: Path) -> None:
    settings = _settings(tmp_path, auth_tokens=["s3cret"])
    with TestClient(create_app(settings, start_jobs=False)) as c:
        body = {"kind": "selftest.sleep", "params": {}}
        assert c.post("/api/v1/jobs", json=body).status_code == 401
        auth = {"Authorization": "Bearer s3cret"}
        r = c.post("/api/v1/jobs", json=body, headers=auth)
        assert r.status_code == 201 and r.json()["state"] == "queued"
        job_id = r.json()["id"]
        assert r.json()["created_by"] == "token-1"
        assert c.get(f"/api/v1/jobs/{job_id}").status_code == 401
        with pytest.raises(WebSocketDenialResponse):
            c.websocket_connect(f"/api/v1/jobs/{job_id}/ws").__enter__()
        with c.websocket_connect(f"/api/v1/jobs/{job_id}/ws", headers=auth) as ws:
            first = ws.receive_json()
            assert first["type"] == "state" and first["state"] == "queued"
            assert c.post(f"/api/v1/jobs/{job_id}/cancel", headers=auth).status_code == 200
            last = ws.receive_json()
            assert last["type"] == "state" and last["state"] == "cancelled"
