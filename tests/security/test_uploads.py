"""Uploads: the size of a whole multipart body, rejected uploads that must store nothing, and QR
payloads the databases cannot store; on SQLite and PostgreSQL (the ``db_url`` fixture).

Issue 13, item 4. Before: a multipart body was exempt from every body limit (only each file
was counted, after Starlette had parsed and spooled the whole body); a capture naming an
unknown part, session or station was refused after its three files were in the store (files
without a row); a camera.json that is not UTF-8 or nests too deeply, and a QR code whose bytes
are not UTF-8, were 500s.
"""

from __future__ import annotations

import asyncio
import io
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import segno
import sqlalchemy as sa
from fastapi.testclient import TestClient
from PIL import Image

from backend.api import create_app
from backend.api.middleware import MULTIPART_PART_OVERHEAD_BYTES
from backend.core.settings import Settings
from backend.db.migrate import upgrade
from backend.perception import DecodedMarker
from tests.perception.test_capture import make_capture_files
from tests.security.test_bad_input import PROBLEM, assert_problem, stored_files

API = "/api/v1"
LIMIT = 20_000
"""``max_upload_bytes`` of these tests [bytes]."""


@pytest.fixture
def client(db_url: str, tmp_path: Path) -> Iterator[TestClient]:
    upgrade(db_url)
    settings = Settings(
        data_dir=tmp_path, database_url=db_url, max_upload_bytes=LIMIT, max_json_body_bytes=LIMIT
    )
    with TestClient(create_app(settings, start_jobs=False), raise_server_exceptions=False) as c:
        yield c


def _png(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="PNG")
    return buf.getvalue()


def capture_upload(
    files: dict[str, bytes] | None = None, **replace: bytes
) -> dict[str, tuple[str, bytes, str]]:
    """The ``files=`` of a capture upload (``make_capture_files`` unless given)."""
    f = dict(files or make_capture_files())
    f.update(replace)
    return {
        "rgb": ("rgb.png", f["rgb_png"], "image/png"),
        "depth": ("depth.png", f["depth_png"], "image/png"),
        "camera": ("camera.json", f["camera_json"], "application/json"),
    }


def qr_capture_files(payload: bytes | str) -> dict[str, bytes]:
    """A capture whose colour image is the QR code of ``payload`` (byte mode)."""
    code = segno.make(payload, micro=False, error="m", mode="byte")
    buf = io.BytesIO()
    code.save(buf, kind="png", scale=6, border=4)
    rgb = np.array(Image.open(io.BytesIO(buf.getvalue())).convert("RGB"))
    h, w = rgb.shape[:2]
    cam = {
        "width": w,
        "height": h,
        "K": [[200.0, 0, w / 2], [0, 200.0, h / 2], [0, 0, 1]],
        "depth_scale": 1e-4,
        "T_base_camera": np.eye(4).tolist(),
    }
    depth = np.full((h, w), 5000, dtype=np.uint16)
    return {"rgb_png": _png(rgb), "depth_png": _png(depth), "camera_json": json.dumps(cam).encode()}


def rows(client: TestClient, table: str) -> int:
    services = client.app.state.services  # type: ignore[attr-defined]
    with services.session_factory() as s:
        return int(s.scalar(sa.text(f"SELECT count(*) FROM {table}")))


def assert_every_file_has_a_row(client: TestClient) -> None:
    services = client.app.state.services  # type: ignore[attr-defined]
    with services.session_factory() as s:
        digests = set(s.scalars(sa.text("SELECT digest FROM artifacts")))
    assert {p.name for p in stored_files(client)} <= digests


# -- the whole multipart body -------------------------------------------------------------------


def test_a_multipart_body_over_the_sum_of_its_parts_is_413_before_it_is_read(
    client: TestClient,
) -> None:
    app = client.app
    received: list[str] = []

    async def receive() -> dict[str, Any]:
        received.append("read")
        return {"type": "http.request", "body": b"", "more_body": False}

    sent: list[dict[str, Any]] = []

    async def send(message: dict[str, Any]) -> None:
        sent.append(message)

    def scope(path: str, length: int) -> dict[str, Any]:
        headers = [
            (b"content-type", b"multipart/form-data; boundary=xyz"),
            (b"content-length", str(length).encode()),
            (b"host", b"testserver"),
        ]
        return {
            "type": "http", "http_version": "1.1", "method": "POST", "path": path,
            "raw_path": path.encode(), "root_path": "", "scheme": "http", "query_string": b"",
            "headers": headers, "client": ("testclient", 1), "server": ("testserver", 80),
            "app": app, "state": {},
        }  # fmt: skip

    # The sum of the parts: one file for an artifact, three files and three ids for a capture.
    part = MULTIPART_PART_OVERHEAD_BYTES
    limits = {
        f"{API}/artifacts": LIMIT + 2 * part,
        f"{API}/captures": 3 * LIMIT + 3 * 4 * 32 + 7 * part,
    }
    for path, limit in limits.items():
        sent.clear()
        asyncio.run(app(scope(path, limit + 1), receive, send))  # type: ignore[arg-type]
        assert sent[0]["status"] == 413 and received == [], path
        body = json.loads(sent[1]["body"])
        assert body["status"] == 413 and f"{limit} bytes" in body["detail"]
        sent.clear()
        asyncio.run(app(scope(path, limit), receive, send))  # type: ignore[arg-type]
        assert sent[0]["status"] == 422 and received == ["read"], path  # read, then malformed
        received.clear()
    assert rows(client, "artifacts") == 0 and stored_files(client) == []


def test_a_chunked_multipart_body_is_counted_and_refused_and_stores_nothing(
    client: TestClient,
) -> None:
    def chunks() -> Iterator[bytes]:
        yield b'--xyz\r\nContent-Disposition: form-data; name="file"; filename="a.bin"\r\n\r\n'
        for _ in range(30):
            yield b"0" * 2000
        yield b"\r\n--xyz--\r\n"

    headers = {"content-type": "multipart/form-data; boundary=xyz"}
    r = client.post(f"{API}/artifacts", content=chunks(), headers=headers)
    assert_problem(r, 413)
    r = client.post(f"{API}/parts", content=chunks(), headers=headers)  # not an upload route
    assert_problem(r, 413)
    assert rows(client, "artifacts") == 0 and stored_files(client) == []
    ok = client.post(f"{API}/artifacts", files={"file": ("a.bin", b"0" * (LIMIT - 10))})
    assert ok.status_code == 201, ok.text


def test_malformed_multipart_is_a_422_naming_the_body(client: TestClient) -> None:
    headers = {"content-type": "multipart/form-data; boundary=xyz"}
    problem = assert_problem(
        client.post(f"{API}/artifacts", content=b"garbage", headers=headers), 422
    )
    assert problem["errors"][0]["loc"] == "body"
    r = client.post(
        f"{API}/artifacts", content=b"x", headers={"content-type": "multipart/form-data"}
    )
    assert_problem(r, 422, "body")


# -- rejected uploads store no file -----------------------------------------------------------

UNKNOWN = "0" * 32


def test_rejected_uploads_leave_no_file_without_a_row(client: TestClient) -> None:
    part = client.post(f"{API}/parts", json={"name": "hull"}).json()["id"]
    s1 = client.post(f"{API}/sessions", json={"part_id": part}).json()["id"]
    s2 = client.post(f"{API}/sessions", json={}).json()["id"]
    station = client.post(f"{API}/sessions/{s2}/stations", json={}).json()["id"]
    deep = b'{"K":' + b"[" * 100_000 + b"]" * 100_000 + b"}"
    f = make_capture_files()
    camera = json.loads(f["camera_json"])
    nul_scene = json.dumps({**camera, "scene": "a\x00b"}).encode()
    long_scene = json.dumps({**camera, "scene": "s" * 129}).encode()
    rejected: list[tuple[dict[str, Any], dict[str, str], int]] = [
        (capture_upload(), {"part_id": UNKNOWN}, 404),
        (capture_upload(), {"session_id": UNKNOWN}, 404),
        (capture_upload(), {"station_id": UNKNOWN}, 404),
        (capture_upload(), {"session_id": s1, "station_id": station}, 409),
        (capture_upload(), {"part_id": "a\x00b"}, 422),
        (capture_upload(rgb_png=f["rgb_png"][:100]), {}, 422),
        (capture_upload(camera_json=b"\x89PNG not json \xff"), {}, 422),
        (capture_upload(camera_json=deep[: LIMIT - 1]), {}, 422),
        (capture_upload(camera_json=nul_scene), {}, 422),
        (capture_upload(camera_json=long_scene), {}, 422),
        (capture_upload(depth_png=b"0" * (LIMIT + 1)), {}, 413),
    ]
    for files, data, status in rejected:
        r = client.post(f"{API}/captures", files=files, data=data)
        assert r.status_code == status, (data, r.text)
        assert r.headers["content-type"] == PROBLEM
        assert rows(client, "artifacts") == 0 and rows(client, "captures") == 0
        assert stored_files(client) == [], data
    r = client.post(f"{API}/artifacts", files={"file": ("a.bin", b"x" * (LIMIT + 1))})
    assert_problem(r, 413)
    r = client.post(f"{API}/artifacts", files={"file": ("a.bin", b"x", "a/" + "b" * 127)})
    assert_problem(r, 422, "file.content_type")
    assert stored_files(client) == []
    ok = client.post(f"{API}/captures", files=capture_upload(), data={"station_id": station})
    assert ok.status_code == 201, ok.text
    assert len(stored_files(client)) == rows(client, "artifacts") == 3
    assert_every_file_has_a_row(client)


def test_a_camera_json_nested_too_deeply_is_422(db_url: str, tmp_path: Path) -> None:
    upgrade(db_url)
    settings = Settings(data_dir=tmp_path, database_url=db_url)
    with TestClient(create_app(settings, start_jobs=False), raise_server_exceptions=False) as c:
        deep = b'{"K":' + b"[" * 100_000 + b"]" * 100_000 + b"}"
        r = c.post(f"{API}/captures", files=capture_upload(camera_json=deep))
        problem = assert_problem(r, 422, "camera.json")
        assert "nested too deeply" in problem["detail"]
        assert stored_files(c) == []


# -- QR payloads ------------------------------------------------------------------------------


def test_qr_codes_with_nul_or_bytes_that_are_not_text_are_stored_without_500(
    client: TestClient,
) -> None:
    client.post(f"{API}/parts", json={"name": "AB", "markers": [{"payload": "AB"}]})
    for payload in (b"AB\x00CD", b"\xed\xa0\x80x", b"\xff\xfe\x00"):
        r = client.post(f"{API}/captures", files=capture_upload(qr_capture_files(payload)))
        assert r.status_code == 201, (payload, r.text)
        for marker in r.json()["markers"]:
            assert "\x00" not in marker["payload"]
    assert_every_file_has_a_row(client)


def test_decoded_payloads_with_nul_or_surrogates_are_made_storable(
    client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    from backend.jobs import capture_io

    corners = np.array([[1.0, 1.0], [9.0, 1.0], [9.0, 9.0], [1.0, 9.0]])

    def decoded(image: Any) -> tuple[DecodedMarker, ...]:
        return tuple(
            DecodedMarker(p, corners, "zxing", False) for p in ("HULL\x00X", "x\ud800y", "HULL")
        )

    monkeypatch.setattr(capture_io, "decode_markers", decoded)
    part = client.post(f"{API}/parts", json={"name": "p", "markers": [{"payload": "HULL"}]})
    r = client.post(f"{API}/captures", files=capture_upload())
    assert r.status_code == 201, r.text
    payloads = [m["payload"] for m in r.json()["markers"]]
    assert payloads == ["HULL\ufffdX", "x\ufffdy", "HULL"]
    assert r.json()["part_id"] == part.json()["id"]  # the readable code still attaches it
    got = client.get(f"{API}/captures/{r.json()['id']}").json()
    assert [m["payload"] for m in got["markers"]] == payloads
