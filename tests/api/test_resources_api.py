"""Parts, captures and artifacts over REST: round trips and bad input rejected with a 4xx."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterator
from pathlib import Path

import pytest
import sqlalchemy as sa
from fastapi.testclient import TestClient

from backend.api import create_app
from backend.core.settings import Settings
from backend.db.migrate import upgrade
from tests.perception.test_capture import make_capture_files

PROBLEM = "application/problem+json"


@pytest.fixture
def client(db_url: str, tmp_path: Path) -> Iterator[TestClient]:
    upgrade(db_url)
    settings = Settings(
        data_dir=tmp_path, database_url=db_url, max_upload_bytes=200_000, auth_tokens=["s3cret"]
    )
    with TestClient(create_app(settings, start_jobs=False)) as c:
        c.headers["Authorization"] = "Bearer s3cret"
        yield c


def _files(**override: bytes) -> dict[str, tuple[str, bytes, str]]:
    f = make_capture_files()
    data = {"rgb": f["rgb_png"], "depth": f["depth_png"], "camera": f["camera_json"], **override}
    return {
        "rgb": ("rgb.png", data["rgb"], "image/png"),
        "depth": ("depth.png", data["depth"], "image/png"),
        "camera": ("camera.json", data["camera"], "application/json"),
    }


def _count(client: TestClient, table: str) -> int:
    services = client.app.state.services  # type: ignore[attr-defined]
    with services.session_factory() as s:
        return int(s.scalar(sa.text(f"SELECT count(*) FROM {table}")))


def test_health_and_ready(client: TestClient) -> None:
    assert client.get("/healthz").json() == {"status": "ok"}
    r = client.get("/readyz")
    assert r.status_code == 200 and r.json()["checks"]["database"] == "ok"


def test_part_lifecycle_and_history(client: TestClient) -> None:
    r = client.post(
        "/api/v1/parts",
        json={"name": "Severn 17-01", "markers": [{"payload": "HULL-17-01/A", "size_m": 0.1}]},
    )
    assert r.status_code == 201, r.text
    part = r.json()
    assert client.get(f"/api/v1/parts/{part['id']}").json()["name"] == "Severn 17-01"
    by_qr = client.get("/api/v1/parts/by-qr", params={"payload": "HULL-17-01/A"})
    assert by_qr.status_code == 200 and by_qr.json()["id"] == part["id"]
    assert client.get("/api/v1/parts", params={"q": "17-01/a"}).json()["count"] == 1
    r = client.post("/api/v1/captures", files=_files(), data={"part_id": part["id"]})
    assert r.status_code == 201, r.text
    hist = client.get("/api/v1/parts/by-qr/history", params={"payload": "HULL-17-01/A"}).json()
    assert [e["kind"] for e in hist["data"]] == ["capture"]
    assert hist["data"][0]["id"] == r.json()["id"]


def test_duplicate_payload_is_409(client: TestClient) -> None:
    body = {"name": "a", "markers": [{"payload": "X1"}]}
    assert client.post("/api/v1/parts", json=body).status_code == 201
    r = client.post("/api/v1/parts", json={"name": "b", "markers": [{"payload": "X1"}]})
    assert r.status_code == 409 and r.headers["content-type"] == PROBLEM


def test_unknown_part_and_qr_are_404(client: TestClient) -> None:
    assert client.get("/api/v1/parts/0123").status_code == 404
    r = client.get("/api/v1/parts/by-qr", params={"payload": "nope"})
    assert r.status_code == 404 and "nope" in r.json()["detail"]


def test_writes_need_token(client: TestClient) -> None:
    r = client.post("/api/v1/parts", json={"name": "x"}, headers={"Authorization": "Bearer no"})
    assert r.status_code == 401
    assert client.get("/api/v1/parts").status_code == 200  # reads stay open


def test_capture_upload_roundtrip_and_download(client: TestClient) -> None:
    files = _files()
    r = client.post("/api/v1/captures", files=files)
    assert r.status_code == 201, r.text
    cap = r.json()
    assert cap["intrinsics"]["width"] == 64 and cap["source"] == "upload"
    art = client.get(f"/api/v1/artifacts/{cap['rgb_digest']}")
    assert art.status_code == 200 and art.content == files["rgb"][1]
    assert hashlib.sha256(art.content).hexdigest() == cap["rgb_digest"]
    z = client.get(f"/api/v1/captures/{cap['id']}/files.zip")
    assert z.status_code == 200 and z.headers["content-type"] == "application/zip"


@pytest.mark.parametrize(
    ("override", "field"),
    [
        ("truncated_rgb", "rgb.png"),
        ("depth_8bit", "depth.png"),
        ("zero_fx", "camera.json.K"),
        ("bad_json", "camera.json"),
        ("huge_rgb", "rgb.png"),
        ("bomb_rgb", "rgb.png"),
    ],
)
def test_bad_captures_rejected_nothing_written(
    client: TestClient, override: str, field: str
) -> None:
    import numpy as np

    from tests.perception.test_capture import _png, _png_header_only

    good = make_capture_files()
    cam = json.loads(good["camera_json"])
    cam["K"][0][0] = 0.0
    bad = {
        "truncated_rgb": {"rgb": good["rgb_png"][:300]},
        "depth_8bit": {"depth": _png(np.zeros((48, 64), dtype=np.uint8))},
        "zero_fx": {"camera": json.dumps(cam).encode()},
        "bad_json": {"camera": b"{"},
        "huge_rgb": {"rgb": _png_header_only(7000, 7000)},
        "bomb_rgb": {"rgb": _png_header_only(16000, 16000)},
    }[override]
    r = client.post("/api/v1/captures", files=_files(**bad))
    assert r.status_code == 422, r.text
    assert r.headers["content-type"] == PROBLEM
    assert r.json()["errors"][0]["loc"].startswith(field)
    assert _count(client, "captures") == 0 and _count(client, "artifacts") == 0


def test_missing_file_is_422(client: TestClient) -> None:
    files = _files()
    del files["depth"]
    r = client.post("/api/v1/captures", files=files)
    assert r.status_code == 422 and r.headers["content-type"] == PROBLEM
    assert any("depth" in e["loc"] for e in r.json()["errors"])


def test_over_limit_upload_is_413(client: TestClient) -> None:
    r = client.post("/api/v1/captures", files=_files(rgb=b"\x89PNG\r\n\x1a\n" + b"0" * 300_000))
    assert r.status_code == 413 and r.headers["content-type"] == PROBLEM
    r = client.post("/api/v1/artifacts", files={"file": ("big.bin", b"0" * 300_000)})
    assert r.status_code == 413
    assert _count(client, "artifacts") == 0
    store_root = client.app.state.services.store  # type: ignore[attr-defined]
    assert not [p for p in Path(str(store_root.root)).rglob("*") if p.is_file()]


@pytest.mark.parametrize("name", ["..%2F..%2Fetc%2Fpasswd", "ABC", "0" * 63, "g" * 64])
def test_artifact_name_traversal_rejected(client: TestClient, name: str) -> None:
    r = client.get(f"/api/v1/artifacts/{name}")
    assert r.status_code in (404, 422), r.text
    assert r.headers["content-type"] == PROBLEM


def test_artifact_upload_idempotent(client: TestClient) -> None:
    a = client.post("/api/v1/artifacts", files={"file": ("a.bin", b"hello")}).json()
    b = client.post("/api/v1/artifacts", files={"file": ("a.bin", b"hello")}).json()
    assert a["digest"] == b["digest"] == hashlib.sha256(b"hello").hexdigest()
    assert _count(client, "artifacts") == 1


def _capture_showing(*payloads: str) -> dict[str, tuple[str, bytes, str]]:
    """A 480 × 240 capture whose colour image shows a QR code per payload, side by side."""
    import cv2
    import numpy as np

    w, h = 480, 240
    rgb = np.full((h, w, 3), 200, dtype=np.uint8)
    for i, payload in enumerate(payloads):
        code = cv2.QRCodeEncoder.create().encode(payload)
        code = cv2.resize(code, None, fx=5, fy=5, interpolation=cv2.INTER_NEAREST)
        y0, x0 = 20, 20 + i * 230
        rgb[y0 : y0 + code.shape[0], x0 : x0 + code.shape[1]] = code[..., None]
    f = make_capture_files(w, h)
    ok, png = cv2.imencode(".png", rgb[..., ::-1])
    assert ok
    return _files(rgb=png.tobytes(), depth=f["depth_png"], camera=f["camera_json"])


def test_capture_showing_a_registered_code_is_attached_to_its_part(client: TestClient) -> None:
    a = client.post("/api/v1/parts", json={"name": "a", "markers": [{"payload": "HULL-A/1"}]})
    b = client.post("/api/v1/parts", json={"name": "b", "markers": [{"payload": "HULL-B/1"}]})
    part_a, part_b = a.json()["id"], b.json()["id"]
    r = client.post("/api/v1/captures", files=_capture_showing("HULL-A/1", "UNREGISTERED"))
    assert r.status_code == 201, r.text
    cap = r.json()
    assert cap["part_id"] == part_a
    assert sorted(m["payload"] for m in cap["markers"]) == ["HULL-A/1", "UNREGISTERED"]
    x0 = min(p[0] for p in cap["markers"][0]["corners_px"])
    # the module grid's left edge: the 2-module quiet zone (10 px) into the code's image,
    # at the edge of pixel 30 (its centre is at 30)
    assert abs(x0 - 29.5) < 0.2, x0
    hist = client.get("/api/v1/parts/by-qr/history", params={"payload": "HULL-A/1"}).json()
    assert [e["id"] for e in hist["data"]] == [cap["id"]]
    # codes of two parts: attached to neither, the codes still listed
    both = client.post("/api/v1/captures", files=_capture_showing("HULL-A/1", "HULL-B/1")).json()
    assert both["part_id"] is None and len(both["markers"]) == 2
    # a part given by the operator stands
    given = client.post(
        "/api/v1/captures", files=_capture_showing("HULL-A/1"), data={"part_id": part_b}
    ).json()
    assert given["part_id"] == part_b


@pytest.mark.parametrize("path", ["/api/v1/parts", "/api/v1/captures", "/api/v1/jobs"])
def test_list_offsets_beyond_sql_are_422(client: TestClient, path: str) -> None:
    top = 2**63 - 1
    ok = client.get(path, params={"offset": top})
    assert ok.status_code == 200, ok.text
    assert ok.json()["data"] == []
    for bad in (top + 1, 10**30, -1):
        r = client.get(path, params={"offset": bad})
        assert r.status_code == 422 and r.headers["content-type"] == PROBLEM, (bad, r.text)
        assert r.json()["errors"][0]["loc"].endswith("offset")


def test_uploaded_artifacts_never_run_as_pages_and_keep_any_name(client: TestClient) -> None:
    name = "Prüfbericht ✓.html"
    up = client.post(
        "/api/v1/artifacts", files={"file": (name, b"<script>alert(1)</script>", "text/html")}
    )
    assert up.status_code == 201, up.text
    digest = up.json()["digest"]
    for _ in range(2):  # the name does not break later reads
        r = client.get(f"/api/v1/artifacts/{digest}")
        assert r.status_code == 200 and r.content == b"<script>alert(1)</script>"
        disposition = r.headers["content-disposition"]
        assert disposition.startswith("attachment;")
        assert "filename*=UTF-8''Pr%C3%BCfbericht%20%E2%9C%93.html" in disposition
        assert r.headers["x-content-type-options"] == "nosniff"
        assert r.headers["content-security-policy"] == "sandbox"
    png = client.post("/api/v1/artifacts", files={"file": ("a.png", b"\x89PNG-ish", "image/png")})
    r = client.get(f"/api/v1/artifacts/{png.json()['digest']}")
    assert r.headers["content-disposition"] == 'inline; filename="a.png"'


def test_an_artifact_lost_from_disk_is_404_without_the_store_path(
    client: TestClient, tmp_path: Path
) -> None:
    up = client.post("/api/v1/artifacts", files={"file": ("x.bin", b"lost bytes", None)})
    digest = up.json()["digest"]
    services = client.app.state.services  # type: ignore[attr-defined]
    services.store.path(digest).unlink()
    r = client.get(f"/api/v1/artifacts/{digest}")
    assert r.status_code == 404 and r.headers["content-type"] == PROBLEM
    assert digest in r.json()["detail"] and str(tmp_path) not in r.text
