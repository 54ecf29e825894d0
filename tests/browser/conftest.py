"""A real hullscan cell for browser tests: API (uvicorn) + viewer on free ports, SQLite in tmp."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest

ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
PART_QR = "HULL-SECTION-01/A"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Cell:
    api_url: str
    viewer_url: str
    viewer: Any  # frontend.viewer.ViewerHandle
    part_id: str
    http: httpx.Client


@contextmanager
def running_service(settings: Any) -> Iterator[tuple[str, Any]]:
    """The API (uvicorn, in a thread) and the viewer as ``hullscan run`` starts them.

    Yields the API's URL and the viewer handle once ``/healthz`` answers.
    """
    import uvicorn

    from backend.api import create_app, viewer_token
    from backend.db.migrate import upgrade
    from frontend.viewer import start_viewer
    from sim.provider import SimCellProvider

    upgrade(settings.resolved_database_url)
    server = uvicorn.Server(
        uvicorn.Config(
            create_app(settings), host="127.0.0.1", port=settings.api_port, log_level="warning"
        )
    )
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    token = (lambda: viewer_token(settings)) if settings.auth_enabled else None
    viewer = start_viewer(settings, token=token, cell=SimCellProvider())
    api_url = f"http://127.0.0.1:{settings.api_port}"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"{api_url}/healthz").status_code == 200:
                break
        except httpx.HTTPError:
            time.sleep(0.2)
    try:
        yield api_url, viewer
    finally:
        viewer.stop()
        server.should_exit = True
        thread.join(timeout=30)


@pytest.fixture(scope="module")
def cell(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Cell]:
    from backend.core.settings import Settings

    data = tmp_path_factory.mktemp("cell")
    settings = Settings(data_dir=data, api_port=free_port(), viewer_port=free_port(), job_workers=1)
    with (
        running_service(settings) as (api_url, viewer),
        httpx.Client(base_url=api_url, timeout=30.0) as http,
    ):
        part = http.post(
            "/api/v1/parts", json={"name": "Hull section 01", "markers": [{"payload": PART_QR}]}
        )
        assert part.status_code == 201, part.text
        yield Cell(api_url, viewer.url, viewer, part.json()["id"], http)


@pytest.fixture
def chromium(chromium_path: str) -> Iterator[Any]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=chromium_path, args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()
