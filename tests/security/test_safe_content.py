"""Safe content: what the service sends can only be shown as what it says it is.

Issue 13, item 3. Artifacts go out only with the Content-Types of a fixed list (anything
else as ``application/octet-stream``, an attachment); every response carries
``X-Content-Type-Options: nosniff``; the static pages carry a Content-Security-Policy that
runs only their own script files (none inline); problems name no server path or traceback.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from backend.api import create_app
from backend.api.routes.artifacts import SERVED_MEDIA_TYPES
from backend.core.settings import Settings
from backend.db.migrate import upgrade
from frontend._web import PAGE_CSP, PAGES, STATIC_DIR
from tests.security.test_bad_input import assert_problem

API = "/api/v1"


@pytest.fixture
def client(tmp_path: Path) -> Iterator[TestClient]:
    settings = Settings(data_dir=tmp_path, viewer_port=1, max_json_body_bytes=4096)
    upgrade(settings.resolved_database_url)
    with TestClient(create_app(settings, start_jobs=False), raise_server_exceptions=False) as c:
        yield c


def _upload(client: TestClient, data: bytes, media_type: str, name: str = "f") -> str:
    r = client.post(f"{API}/artifacts", files={"file": (name, data, media_type)})
    assert r.status_code == 201, r.text
    digest: str = r.json()["digest"]
    return digest


# -- artifacts ----------------------------------------------------------------------------------

SERVED_AS = [
    ("text/html", "application/octet-stream", "attachment"),
    ("image/svg+xml", "application/octet-stream", "attachment"),
    ("application/javascript", "application/octet-stream", "attachment"),
    ("application/xhtml+xml", "application/octet-stream", "attachment"),
    ("text/plain; charset=utf-16", "text/plain", "inline"),
    ("IMAGE/PNG", "image/png", "inline"),
    ("application/json", "application/json", "inline"),
    ("application/zip", "application/zip", "inline"),
    ("application/octet-stream", "application/octet-stream", "attachment"),
    ("x/" + "y" * 40, "application/octet-stream", "attachment"),
]


@pytest.mark.parametrize(("stored", "served", "disposition"), SERVED_AS)
def test_artifacts_are_served_only_as_listed_types(
    client: TestClient, stored: str, served: str, disposition: str
) -> None:
    digest = _upload(client, f"<script>alert(1)</script>{stored}".encode(), stored, "x.html")
    assert client.get(f"{API}/artifacts/{digest}/meta").json()["media_type"] == stored
    r = client.get(f"{API}/artifacts/{digest}")
    assert r.status_code == 200
    assert r.headers["content-type"].split(";")[0] == served
    assert served in SERVED_MEDIA_TYPES
    assert r.headers["content-disposition"].startswith(disposition)
    assert r.headers["x-content-type-options"] == "nosniff"
    assert r.headers["content-security-policy"] == "sandbox"


def test_the_openapi_document_lists_the_served_types(client: TestClient) -> None:
    doc = client.get("/openapi.json").json()
    content = doc["paths"][f"{API}/artifacts/{{digest}}"]["get"]["responses"]["200"]["content"]
    assert set(content) == SERVED_MEDIA_TYPES


# -- nosniff everywhere -------------------------------------------------------------------------


def test_every_response_is_nosniff(client: TestClient) -> None:
    app: FastAPI = client.app  # type: ignore[assignment]

    def broken() -> None:
        raise PermissionError(13, "Permission denied", "/srv/hullscan/data/secret")

    app.add_api_route(f"{API}/broken", broken)
    digest = _upload(client, b"abc", "text/plain")
    requests = [
        ("GET", "/", 200),
        ("GET", "/login", 200),
        ("GET", "/static/app.js", 200),
        ("GET", "/static/style.css", 200),
        ("GET", "/static/nope.js", 404),
        ("GET", "/ui/config.json", 200),
        ("GET", "/healthz", 200),
        ("GET", "/openapi.json", 200),
        ("GET", "/docs", 200),
        ("GET", f"{API}/parts", 200),
        ("GET", f"{API}/parts/{'0' * 32}", 404),
        ("GET", f"{API}/parts?limit=0", 422),
        ("DELETE", f"{API}/parts", 405),
        ("GET", f"{API}/nothing-here", 404),
        ("GET", f"{API}/artifacts/{digest}", 200),
        ("GET", f"{API}/broken", 500),
        ("GET", "/viewer/", None),  # no viser behind it here: whatever the relay answers
    ]
    for method, path, status in requests:
        r = client.request(method, path)
        if status is not None:
            assert r.status_code == status, (path, r.text)
        assert r.headers.get("x-content-type-options") == "nosniff", (path, r.status_code)
    big = client.post(f"{API}/parts", content=b"{" + b" " * 5000 + b"}")
    assert big.status_code == 413 and big.headers["x-content-type-options"] == "nosniff"


# -- the static pages ---------------------------------------------------------------------------


@pytest.mark.parametrize("path", [*PAGES, "/static/index.html"])
def test_static_pages_carry_a_csp_that_allows_only_own_script_files(
    client: TestClient, path: str
) -> None:
    r = client.get(path)
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    csp = r.headers["content-security-policy"]
    assert csp == PAGE_CSP
    directives = dict(d.strip().split(" ", 1) for d in csp.split(";"))
    assert directives["script-src"] == "'self'" and directives["object-src"] == "'none'"
    assert "unsafe" not in csp and directives["frame-ancestors"] == "'none'"
    for src in re.findall(r'<script src="([^"]+)"', r.text):
        assert src.startswith("/static/") and client.get(src).status_code == 200


@pytest.mark.parametrize("page", sorted(p.name for p in STATIC_DIR.glob("*.html")))
def test_static_pages_have_nothing_inline_that_the_csp_would_block(page: str) -> None:
    html = (STATIC_DIR / page).read_text()
    assert re.findall(r"<script(?![^>]*\ssrc=)[^>]*>", html) == []  # no inline script
    assert re.findall(r"\son[a-z]+\s*=", html) == []  # no inline event handler
    assert "style=" not in html and "<style" not in html and "javascript:" not in html
    for script in STATIC_DIR.glob("*.js"):
        text = script.read_text()
        assert "eval(" not in text and "new Function" not in text and "innerHTML" not in text


# -- problems -----------------------------------------------------------------------------------


def test_problems_name_no_server_path_or_traceback(
    client: TestClient, caplog: pytest.LogCaptureFixture
) -> None:
    app: FastAPI = client.app  # type: ignore[assignment]
    store = app.state.services.store
    root = str(store.root)

    def broken() -> None:
        raise PermissionError(13, "Permission denied", f"{root}/ab/cd/secret")

    app.add_api_route(f"{API}/broken", broken)
    digest = _upload(client, b"gone soon", "text/plain")
    store.path(digest).unlink()  # the row is there, the file is not
    with caplog.at_level(logging.ERROR, logger="backend.api"):
        answers = [
            assert_problem(client.get(f"{API}/broken"), 500),
            assert_problem(client.get(f"{API}/artifacts/{digest}"), 404),
            assert_problem(client.get(f"{API}/artifacts/..%5Cetc%5Cpasswd/meta"), 422),
            assert_problem(client.get(f"{API}/parts?limit=abc"), 422),
            assert_problem(client.post(f"{API}/jobs", content=b'{"kind": ['), 422),
        ]
    for body in answers:
        text = str(body)
        assert root not in text and "Traceback" not in text and 'File "' not in text
        assert "PermissionError" not in text and "/srv" not in text
        for error in body.get("errors", []):
            assert set(error) == {"loc", "msg"}  # no echo of the input or parser context
    assert any(root in str(rec.exc_info[1]) for rec in caplog.records if rec.exc_info)
