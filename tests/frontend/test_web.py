"""The static pages are served at / next to the API without hiding any API route."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from backend.api import create_app
from backend.core.settings import Settings
from backend.db.migrate import upgrade
from frontend import mount_static


@pytest.fixture
def client(tmp_path: Path) -> Iterator[TestClient]:
    settings = Settings(data_dir=tmp_path, viewer_port=8123)
    upgrade(settings.resolved_database_url)
    app = create_app(settings, start_jobs=False)
    mount_static(app)
    with TestClient(app) as c:
        yield c


@pytest.mark.parametrize(
    ("path", "marker"), [("/", "Parts"), ("/part", "History"), ("/jobs", "Jobs")]
)
def test_pages(client: TestClient, path: str, marker: str) -> None:
    r = client.get(path)
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    assert f">{marker}" in r.text and "/static/app.js" in r.text


def test_assets_config_and_api_still_served(client: TestClient) -> None:
    assert "function api(" in client.get("/static/app.js").text
    assert client.get("/static/style.css").status_code == 200
    assert client.get("/static/../web.py").status_code == 404
    assert client.get("/ui/config.json").json() == {"viewer": "/viewer/", "api": "/api/v1"}
    assert client.get("/healthz").json() == {"status": "ok"}
    assert client.get("/api/v1/parts").json()["count"] == 0
    assert client.get("/docs").status_code == 200
