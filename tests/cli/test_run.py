"""`hullscan run` on the embedded defaults serves /healthz, the API and the viewer page."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait(url: str, timeout_s: float, proc: subprocess.Popen[bytes]) -> httpx.Response:
    deadline = time.monotonic() + timeout_s
    last: Exception | None = None
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(f"hullscan run exited with {proc.returncode}")
        try:
            return httpx.get(url, timeout=2.0)
        except httpx.HTTPError as exc:
            last = exc
            time.sleep(0.3)
    raise AssertionError(f"{url} did not answer within {timeout_s} s: {last}")


@pytest.mark.slow
def test_run_serves_health_api_and_viewer(tmp_path: Path) -> None:
    api, viewer = _free_port(), _free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("HULLSCAN_")}
    env["HULLSCAN_JOB_WORKERS"] = "1"
    cmd = [sys.executable, "-m", "backend.cli.main", "run", "--port", str(api)]
    cmd += ["--viewer-port", str(viewer), "--data-dir", str(tmp_path / "data")]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        health = _wait(f"http://127.0.0.1:{api}/healthz", 90, proc)
        assert health.json() == {"status": "ok"}
        ready = httpx.get(f"http://127.0.0.1:{api}/readyz", timeout=5)
        assert ready.status_code == 200 and ready.json()["ready"] is True
        assert (tmp_path / "data" / "hullscan.db").is_file()  # SQLite, migrated
        assert httpx.get(f"http://127.0.0.1:{api}/openapi.json", timeout=5).status_code == 200
        page = _wait(f"http://127.0.0.1:{viewer}/", 60, proc)
        assert page.status_code == 200 and "<html" in page.text.lower()
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
