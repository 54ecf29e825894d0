"""Bad input is a 4xx problem document that stores nothing, alike on SQLite and PostgreSQL.

Issue 13, item 4. Before: NUL characters and NaN reached the database (SQLite stored them,
NaN as ``null``; PostgreSQL answered 500), strings past a ``String(N)`` column were stored
on SQLite and a 500 on PostgreSQL, JSON bodies and job params had no size limit, and a 500
carried no request id. Every test here runs on both databases (the ``db_url`` fixture).
"""

from __future__ import annotations

import logging
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
import sqlalchemy as sa
from fastapi import FastAPI
from fastapi.testclient import TestClient

from backend.api import create_app
from backend.core.settings import Settings
from backend.db.migrate import upgrade
from tests.perception.test_capture import make_capture_files

PROBLEM = "application/problem+json"
TABLES = ("parts", "qr_markers", "jobs", "captures", "artifacts")
SCENE = "cfrp_plate"
JSON = {"content-type": "application/json"}


def _app_client(db_url: str, tmp_path: Path, **settings: Any) -> TestClient:
    upgrade(db_url)
    values: dict[str, Any] = {"data_dir": tmp_path, "database_url": db_url}
    values.update(settings)
    app = create_app(Settings(**values), start_jobs=False)
    return TestClient(app, raise_server_exceptions=False)


@pytest.fixture
def client(db_url: str, tmp_path: Path) -> Iterator[TestClient]:
    """The API with its default limits (1 MiB of JSON) on SQLite, then on PostgreSQL."""
    with _app_client(db_url, tmp_path) as c:
        yield c


def app_of(client: TestClient) -> FastAPI:
    app: FastAPI = client.app  # type: ignore[assignment]
    return app


def stored_files(client: TestClient) -> list[Path]:
    """Every file in the artifact store."""
    root = Path(str(app_of(client).state.services.store.root))
    return [p for p in root.rglob("*") if p.is_file()]


def counts(client: TestClient) -> dict[str, int]:
    """Rows in every table a request could have written to."""
    services = app_of(client).state.services
    with services.session_factory() as s:
        return {t: int(s.scalar(sa.text(f"SELECT count(*) FROM {t}"))) for t in TABLES}


def assert_problem(r: httpx.Response, status: int, loc: str | None = None) -> dict[str, Any]:
    """``r`` is a problem document of ``status`` with a request id (and an error at ``loc``)."""
    assert r.status_code == status, r.text
    assert r.headers["content-type"] == PROBLEM
    body: dict[str, Any] = r.json()
    assert body["status"] == status and body["title"]
    assert body["request_id"] == r.headers["x-request-id"]
    if loc is not None:
        assert [e["loc"] for e in body["errors"]] == [loc], body
    return body


def _part(client: TestClient) -> str:
    r = client.post("/api/v1/parts", json={"name": "hull 7", "markers": [{"payload": "H7"}]})
    assert r.status_code == 201, r.text
    part_id: str = r.json()["id"]
    return part_id


# -- NUL characters ---------------------------------------------------------------------------

NUL = "bad\x00text"
M, P, PART = "body.markers.0", "body.params", "body.part_id"
NUL_BODIES = [
    ("/api/v1/parts", {"name": NUL}, "body.name"),
    ("/api/v1/parts", {"name": "p", "description": NUL}, "body.description"),
    ("/api/v1/parts", {"name": "p", "markers": [{"payload": NUL}]}, f"{M}.payload"),
    ("/api/v1/parts", {"name": "p", "markers": [{"payload": "q", "label": NUL}]}, f"{M}.label"),
    ("/api/v1/jobs", {"kind": NUL}, "body.kind"),
    ("/api/v1/jobs", {"kind": "sim.capture", "params": {"scene": NUL}}, "body.params"),
    ("/api/v1/jobs", {"kind": "sim.capture", "params": {"scene": SCENE, NUL: 1}}, "body.params"),
    ("/api/v1/jobs", {"kind": "sim.capture", "params": {"scene": SCENE, "a": [[NUL]]}}, P),
    ("/api/v1/jobs", {"kind": "sim.capture", "params": {"scene": SCENE}, "part_id": NUL}, PART),
    ("/api/v1/captures/simulate", {"scene": NUL}, "body.scene"),
    ("/api/v1/captures/simulate", {"scene": SCENE, "session_id": NUL}, "body.session_id"),
]


@pytest.mark.parametrize(("path", "body", "loc"), NUL_BODIES)
def test_nul_in_a_body_string_is_422(
    client: TestClient, path: str, body: dict[str, Any], loc: str | None
) -> None:
    before = counts(client)
    problem = assert_problem(client.post(path, json=body), 422, loc)
    assert "NUL" in problem["errors"][0]["msg"]
    assert counts(client) == before


NUL_URLS = [
    "/api/v1/parts?q=a%00",
    "/api/v1/parts/by-qr?payload=H7%00",
    "/api/v1/parts/by-qr/history?payload=H7%00",
    "/api/v1/parts/a%00b",
    "/api/v1/parts/a%00b/history",
    "/api/v1/jobs?kind=a%00",
    "/api/v1/jobs?part_id=a%00",
    "/api/v1/jobs/a%00b",
    "/api/v1/jobs/a%00b/events",
    "/api/v1/captures?part_id=a%00",
    "/api/v1/captures?session_id=a%00",
    "/api/v1/captures/a%00b",
    "/api/v1/captures/a%00b/files.zip",
]


@pytest.mark.parametrize("url", NUL_URLS)
def test_nul_in_a_query_or_path_is_422(client: TestClient, url: str) -> None:
    _part(client)
    problem = assert_problem(client.get(url), 422)
    assert problem["errors"][0]["loc"].startswith(("query.", "path."))


def test_nul_in_every_path_parameter_is_a_4xx(client: TestClient) -> None:
    """Every route with a path parameter in the OpenAPI document, any added later too."""
    part_id = _part(client)
    before = counts(client)
    paths = {p: ops for p, ops in client.get("/openapi.json").json()["paths"].items() if "{" in p}
    assert len(paths) >= 8
    for path, operations in paths.items():
        url = re.sub(r"\{[^}]+\}", "a%00b", path)
        for method in operations:
            r = client.request(method, url, json={"payload": "H8"})
            assert 400 <= r.status_code < 500, (method, url, r.text)
            assert r.headers["content-type"] == PROBLEM
    marker = client.post(f"/api/v1/parts/{part_id}/markers", json={"payload": "H\x008"})
    assert_problem(marker, 422, "body.payload")
    assert counts(client) == before


@pytest.mark.parametrize("field", ["part_id", "session_id", "station_id"])
def test_nul_in_capture_metadata_is_422_and_stores_no_file(client: TestClient, field: str) -> None:
    f = make_capture_files()
    files = {
        "rgb": ("rgb.png", f["rgb_png"], "image/png"),
        "depth": ("depth.png", f["depth_png"], "image/png"),
        "camera": ("camera.json", f["camera_json"], "application/json"),
    }
    r = client.post("/api/v1/captures", files=files, data={field: "a\x00b"})
    assert_problem(r, 422, f"body.{field}")
    assert counts(client) == dict.fromkeys(TABLES, 0)
    assert stored_files(client) == []


# -- NaN, ±Infinity and integers past 64 bits ---------------------------------------------------


def _job(params: str, extra: str = "") -> str:
    """A raw ``POST /jobs`` body of a ``sim.capture`` job (JSON with NaN is not for json=)."""
    return '{"kind":"sim.capture","params":{"scene":"' + SCENE + '",' + params + "}" + extra + "}"


T = "body.timeout_s"
SIMULATE = "/api/v1/captures/simulate"


@pytest.mark.parametrize(
    ("path", "raw", "loc"),
    [
        ("/api/v1/jobs", _job('"look_at":[NaN,0,0]'), P),
        ("/api/v1/jobs", _job('"x":{"y":Infinity}'), P),
        ("/api/v1/jobs", _job('"z":[-Infinity]'), P),
        ("/api/v1/jobs", _job('"seed":0', ',"timeout_s":NaN'), T),
        ("/api/v1/jobs", _job('"seed":0', ',"timeout_s":Infinity'), T),
        (SIMULATE, '{"scene":"' + SCENE + '","look_at":[0,NaN,0]}', "body.look_at.1"),
        (SIMULATE, '{"scene":"' + SCENE + '","distance":NaN}', "body.distance"),
        ("/api/v1/parts", '{"name":"p","markers":[{"payload":"q","size_m":NaN}]}', f"{M}.size_m"),
    ],
)
def test_non_finite_numbers_are_422(
    client: TestClient, path: str, raw: str, loc: str | None
) -> None:
    before = counts(client)
    assert_problem(client.post(path, content=raw, headers=JSON), 422, loc)
    assert counts(client) == before


def test_job_params_errors_say_where_and_finite_params_are_stored(client: TestClient) -> None:
    raw = _job('"look_at":[0.5,0,Infinity]')
    problem = assert_problem(client.post("/api/v1/jobs", content=raw, headers=JSON), 422)
    assert problem["errors"][0]["msg"] == "at .look_at[2]: must be a finite number, not inf"
    ok = client.post("/api/v1/jobs", json={"kind": "sim.capture", "params": {"scene": SCENE}})
    assert ok.status_code == 201, ok.text
    params = {"scene": SCENE, "look_at": [0.5, 0, 1.0], "seed": 2**63 - 1}
    ok = client.post("/api/v1/jobs", json={"kind": "sim.capture", "params": params})
    assert ok.status_code == 201, ok.text
    assert ok.json()["params"]["look_at"] == [0.5, 0, 1.0]
    assert counts(client)["jobs"] == 2
    assert client.get("/api/v1/jobs").json()["count"] == 2


@pytest.mark.parametrize("value", [2**63, -(2**63), 10**30])
def test_integers_past_64_bits_in_params_are_422(client: TestClient, value: int) -> None:
    body = {"kind": "sim.capture", "params": {"scene": SCENE, "seed": value}}
    problem = assert_problem(client.post("/api/v1/jobs", json=body), 422, "body.params")
    assert "2^63" in problem["errors"][0]["msg"]
    assert counts(client)["jobs"] == 0


# -- strings longer than their column -----------------------------------------------------------

TOO_LONG = [
    ("/api/v1/parts", {"name": "n" * 201}, "body.name", 200),
    ("/api/v1/parts", {"name": "p", "description": "d" * 10_001}, "body.description", 10_000),
    ("/api/v1/parts", {"name": "p", "markers": [{"payload": "q" * 513}]}, f"{M}.payload", 512),
    (
        "/api/v1/parts",
        {"name": "p", "markers": [{"payload": "q", "label": "l" * 201}]},
        f"{M}.label",
        200,
    ),
    ("/api/v1/jobs", {"kind": "k" * 65}, "body.kind", 64),
    ("/api/v1/jobs", {"kind": "sim.capture", "part_id": "p" * 33}, "body.part_id", 32),
    ("/api/v1/captures/simulate", {"scene": "s" * 129}, "body.scene", 128),
    ("/api/v1/captures/simulate", {"scene": SCENE, "part_id": "p" * 33}, "body.part_id", 32),
]


@pytest.mark.parametrize(("path", "body", "loc", "limit"), TOO_LONG)
def test_strings_past_their_column_are_422_naming_field_and_limit(
    client: TestClient, path: str, body: dict[str, Any], loc: str | None, limit: int
) -> None:
    problem = assert_problem(client.post(path, json=body), 422, loc)
    assert f"at most {limit} characters" in problem["errors"][0]["msg"]
    assert counts(client) == dict.fromkeys(TABLES, 0)


def test_strings_of_exactly_the_column_length_are_stored(client: TestClient) -> None:
    body = {"name": "n" * 200, "markers": [{"payload": "q" * 512, "label": "l" * 200}]}
    r = client.post("/api/v1/parts", json=body)
    assert r.status_code == 201, r.text
    assert r.json()["markers"][0]["payload"] == "q" * 512
    r = client.post("/api/v1/captures/simulate", json={"scene": "s" * 128})
    assert r.status_code in (202, 422), r.text  # an unknown scene may be refused, never a 500
    assert counts(client)["parts"] == 1 and counts(client)["qr_markers"] == 1


def test_an_upload_content_type_past_its_column_is_422_and_stores_no_file(
    client: TestClient,
) -> None:
    r = client.post("/api/v1/artifacts", files={"file": ("a.bin", b"x", "a/" + "b" * 127)})
    problem = assert_problem(r, 422, "file.content_type")
    assert "at most 128" in problem["detail"]
    assert counts(client)["artifacts"] == 0
    assert stored_files(client) == []
    ok = client.post("/api/v1/artifacts", files={"file": ("a.bin", b"x", "a/" + "b" * 126)})
    assert ok.status_code == 201, ok.text


# -- body size, params size and nesting ---------------------------------------------------------


def test_json_body_over_the_limit_is_413_before_parsing(client: TestClient) -> None:
    part = {"name": "p", "description": "d" * 100}
    padded = ('{"name":"p","description":"dd",' + " " * (1 << 20) + '"x":1}').encode()
    r = client.post("/api/v1/parts", content=padded, headers=JSON)
    problem = assert_problem(r, 413)
    assert "1048576 bytes" in problem["detail"]

    def chunked() -> Iterator[bytes]:  # no Content-Length: counted as it arrives
        yield b'{"name":"p",'
        for _ in range(20):
            yield b" " * 60_000
        yield b'"description":"d"}'

    assert_problem(client.post("/api/v1/parts", content=chunked(), headers=JSON), 413)
    assert counts(client) == dict.fromkeys(TABLES, 0)
    assert client.post("/api/v1/parts", json=part).status_code == 201


def test_body_limit_is_a_setting_and_leaves_multipart_to_the_upload_limit(
    db_url: str, tmp_path: Path
) -> None:
    with _app_client(db_url, tmp_path, max_json_body_bytes=2000) as client:
        r = client.post("/api/v1/parts", json={"name": "p", "description": "d" * 3000})
        assert_problem(r, 413)
        ok = client.post("/api/v1/parts", json={"name": "p", "description": "d" * 1000})
        assert ok.status_code == 201, ok.text
        up = client.post("/api/v1/artifacts", files={"file": ("big.bin", b"0" * 50_000)})
        assert up.status_code == 201, up.text
        assert counts(client)["parts"] == 1


def test_job_params_are_bounded_in_size_and_depth(client: TestClient) -> None:
    big = {"kind": "sim.capture", "params": {"scene": SCENE, "pad": "x" * (300 * 1024)}}
    problem = assert_problem(client.post("/api/v1/jobs", json=big), 422, "body.params")
    assert "at most 262144" in problem["errors"][0]["msg"]

    def nested(levels: int) -> dict[str, Any]:
        """Job params whose objects nest ``levels`` deep, the params object included."""
        node: dict[str, Any] = {}
        for _ in range(levels - 2):
            node = {"k": node}
        return {"scene": SCENE, "deep": node}

    deep = {"kind": "sim.capture", "params": nested(33)}
    problem = assert_problem(client.post("/api/v1/jobs", json=deep), 422, "body.params")
    assert "nested deeper than 32 levels" in problem["errors"][0]["msg"]
    assert counts(client)["jobs"] == 0
    ok = client.post("/api/v1/jobs", json={"kind": "sim.capture", "params": nested(32)})
    assert ok.status_code == 201, ok.text


def test_json_nested_past_the_parser_or_not_utf8_is_a_422_naming_the_body(
    client: TestClient,
) -> None:
    raw = '{"kind":"sim.capture","params":{"x":' + "[" * 100_000 + "]" * 100_000 + "}}"
    problem = assert_problem(client.post("/api/v1/jobs", content=raw, headers=JSON), 422, "body")
    assert "nested too deeply" in problem["detail"]
    r = client.post("/api/v1/parts", content=b'{"name": "\xff"}', headers=JSON)
    assert "UTF-8" in assert_problem(r, 422, "body")["detail"]
    assert counts(client)["jobs"] == 0 and counts(client)["parts"] == 0


# -- unexpected errors --------------------------------------------------------------------------


def test_a_500_carries_a_request_id_and_no_internals(
    client: TestClient, caplog: pytest.LogCaptureFixture
) -> None:
    def broken() -> None:
        Path("/srv/hullscan/secret/plan.json").read_text()  # fails, naming a server path

    app_of(client).add_api_route("/api/v1/broken", broken)
    with caplog.at_level(logging.ERROR, logger="backend.api"):
        r = client.get("/api/v1/broken")
    problem = assert_problem(r, 500)
    assert "/srv/hullscan" not in r.text and "Traceback" not in r.text
    assert "FileNotFoundError" not in r.text and "broken" not in problem["detail"]
    request_id = problem["request_id"]
    logged = [rec for rec in caplog.records if request_id in rec.getMessage()]
    assert len(logged) == 1 and logged[0].exc_info is not None
    assert "/srv/hullscan" in str(logged[0].exc_info[1])
    again = client.get("/api/v1/broken")
    assert again.json()["request_id"] != request_id


def test_request_ids_are_the_clients_only_when_they_are_short_tokens(client: TestClient) -> None:
    r = client.get("/api/v1/parts/nope", headers={"X-Request-ID": "trace-42.a"})
    assert assert_problem(r, 404)["request_id"] == "trace-42.a"
    for bad in ("a b", "x" * 65, "<script>"):
        r = client.get("/api/v1/parts", headers={"X-Request-ID": bad})
        assert r.status_code == 200 and r.headers["x-request-id"] != bad
        assert len(r.headers["x-request-id"]) == 32
