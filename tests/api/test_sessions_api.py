"""Inspection sessions, stations, their captures and stitch results over REST (issue 12, item 8).

Every test runs on SQLite and on PostgreSQL (the ``db_url`` fixture of tests/databases.py).
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterator
from datetime import datetime
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
import sqlalchemy as sa
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from backend.api import create_app
from backend.core.settings import Settings
from backend.db import crud
from backend.db.migrate import upgrade
from backend.db.models import Station
from backend.storage import ArtifactInfo
from tests.perception.test_capture import make_capture_files

PROBLEM = "application/problem+json"
API = "/api/v1"
UNKNOWN = "0" * 32


@pytest.fixture
def client(db_url: str, tmp_path: Path) -> Iterator[TestClient]:
    upgrade(db_url)
    settings = Settings(data_dir=tmp_path, database_url=db_url, auth_tokens=["s3cret"])
    with TestClient(create_app(settings, start_jobs=False)) as c:
        c.headers["Authorization"] = "Bearer s3cret"
        yield c


def _db(client: TestClient) -> Session:
    services = client.app.state.services  # type: ignore[attr-defined]
    db: Session = services.session_factory()
    return db


def _count(client: TestClient, table: str) -> int:
    with _db(client) as s:
        return int(s.scalar(sa.text(f"SELECT count(*) FROM {table}")) or 0)


def _problem(r: httpx.Response, status: int) -> dict[str, Any]:
    assert r.status_code == status, r.text
    assert r.headers["content-type"] == PROBLEM
    body: dict[str, Any] = r.json()
    assert body["status"] == status
    return body


def _capture_files() -> dict[str, tuple[str, bytes, str]]:
    f = make_capture_files()
    return {
        "rgb": ("rgb.png", f["rgb_png"], "image/png"),
        "depth": ("depth.png", f["depth_png"], "image/png"),
        "camera": ("camera.json", f["camera_json"], "application/json"),
    }


def _new_session(client: TestClient, **body: Any) -> dict[str, Any]:
    r = client.post(f"{API}/sessions", json=body)
    assert r.status_code == 201, r.text
    out: dict[str, Any] = r.json()
    return out


def _part(client: TestClient, name: str = "hull 17") -> str:
    r = client.post(f"{API}/parts", json={"name": name})
    assert r.status_code == 201, r.text
    part_id: str = r.json()["id"]
    return part_id


# -- sessions ---------------------------------------------------------------------------


def test_session_create_get_list_and_finish(client: TestClient) -> None:
    part_id = _part(client)
    s = _new_session(client, part_id=part_id, operator="Ada", notes="port side, frames 12–30")
    assert (s["part_id"], s["operator"], s["notes"]) == (part_id, "Ada", "port side, frames 12–30")
    assert s["finished_at"] is None and len(s["id"]) == 32
    bare = client.post(f"{API}/sessions")  # no body at all: a session of a part still unknown
    assert bare.status_code == 201, bare.text
    assert bare.json()["part_id"] is None and bare.json()["operator"] is None

    got = client.get(f"{API}/sessions/{s['id']}")
    assert got.status_code == 200
    assert got.json() == {**s, "stations": []}

    everything = client.get(f"{API}/sessions").json()
    assert everything["count"] == 2
    assert {x["id"] for x in everything["data"]} == {s["id"], bare.json()["id"]}
    of_part = client.get(f"{API}/sessions", params={"part_id": part_id}).json()
    assert of_part["count"] == 1 and [x["id"] for x in of_part["data"]] == [s["id"]]
    page = client.get(f"{API}/sessions", params={"offset": 1, "limit": 1}).json()
    assert page["count"] == 2 and len(page["data"]) == 1
    assert page["data"][0]["id"] == everything["data"][1]["id"]
    assert client.get(f"{API}/sessions", params={"part_id": UNKNOWN}).json()["count"] == 0

    done = client.post(f"{API}/sessions/{s['id']}/finish")
    assert done.status_code == 200, done.text
    finished = datetime.fromisoformat(done.json()["finished_at"])
    assert finished >= datetime.fromisoformat(s["started_at"])
    assert (
        client.get(f"{API}/sessions/{s['id']}").json()["finished_at"] == done.json()["finished_at"]
    )
    again = _problem(client.post(f"{API}/sessions/{s['id']}/finish"), 409)
    assert "already finished" in again["detail"]


def test_session_of_an_unknown_part_is_404_and_stores_nothing(client: TestClient) -> None:
    body = _problem(client.post(f"{API}/sessions", json={"part_id": UNKNOWN}), 404)
    assert UNKNOWN in body["detail"]
    assert _count(client, "inspection_sessions") == 0


def test_writes_and_reads_need_the_token(client: TestClient) -> None:
    s = _new_session(client)
    bad = {"Authorization": "Bearer wrong"}
    for path in ("/sessions", f"/sessions/{s['id']}/stations", f"/sessions/{s['id']}/finish"):
        _problem(client.post(f"{API}{path}", json={}, headers=bad), 401)
    assert _count(client, "inspection_sessions") == 1 and _count(client, "stations") == 0
    _problem(client.get(f"{API}/sessions", headers=bad), 401)
    assert s["created_by"] == "token-1"
    assert client.get(f"{API}/sessions/{s['id']}").json()["finished_at"] is None


# -- stations ---------------------------------------------------------------------------


def test_stations_default_and_explicit_index(client: TestClient) -> None:
    sid = _new_session(client)["id"]
    url = f"{API}/sessions/{sid}/stations"
    first = client.post(url)
    assert first.status_code == 201, first.text
    assert first.json()["index"] == 0 and first.json()["T_world_base"] is None
    second = client.post(url, json={"scene": "hull_section", "sim_station": "port-2"}).json()
    assert (second["index"], second["scene"], second["sim_station"]) == (
        1,
        "hull_section",
        "port-2",
    )
    far = client.post(url, json={"index": 7}).json()
    assert far["index"] == 7 and far["session_id"] == sid
    assert client.post(url, json={}).json()["index"] == 8  # one past the highest, not a gap

    listed = client.get(url).json()
    assert listed["count"] == 4 and [st["index"] for st in listed["data"]] == [0, 1, 7, 8]
    detail = client.get(f"{API}/sessions/{sid}").json()
    assert [st["id"] for st in detail["stations"]] == [st["id"] for st in listed["data"]]
    assert client.get(f"{API}/stations/{second['id']}").json() == second

    other = _new_session(client)["id"]  # indices are per session
    assert client.post(f"{API}/sessions/{other}/stations").json()["index"] == 0


def test_duplicate_station_index_is_409_naming_it(client: TestClient) -> None:
    sid = _new_session(client)["id"]
    url = f"{API}/sessions/{sid}/stations"
    assert client.post(url, json={"index": 3}).status_code == 201
    body = _problem(client.post(url, json={"index": 3}), 409)
    assert "station 3" in body["detail"] and body["errors"][0]["loc"] == "index"
    assert _count(client, "stations") == 1


def test_an_index_taken_concurrently_is_409_not_500(
    client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The unique constraint catches what the check cannot: a writer between check and insert."""
    sid = _new_session(client)["id"]

    def racing(session: Session, *, session_id: str, index: int | None, **_: Any) -> Station:
        row = Station(session_id=session_id, index=0 if index is None else index)
        session.add(Station(session_id=session_id, index=row.index))  # the other writer
        session.add(row)
        session.flush()
        return row

    monkeypatch.setattr(crud, "create_station", racing)
    body = _problem(client.post(f"{API}/sessions/{sid}/stations", json={"index": 2}), 409)
    assert "index 2" in body["detail"] and "concurrent" in body["detail"]
    assert _count(client, "stations") == 0


def test_station_pose_is_published_as_a_4x4(client: TestClient) -> None:
    sid = _new_session(client)["id"]
    st = client.post(f"{API}/sessions/{sid}/stations").json()
    T = np.eye(4)
    T[:3, 3] = [1.5, -0.25, 0.0]
    with _db(client) as db:
        crud.set_station_pose(db, station_id=st["id"], T_world_base=T)
        db.commit()
    got = client.get(f"{API}/stations/{st['id']}").json()["T_world_base"]
    np.testing.assert_array_equal(np.asarray(got), T)
    listed = client.get(f"{API}/sessions/{sid}/stations").json()["data"][0]
    assert listed["T_world_base"] == got


# -- captures of a session --------------------------------------------------------------


def test_captures_of_a_session_and_of_its_stations(client: TestClient) -> None:
    part_id = _part(client)
    sid = _new_session(client, part_id=part_id)["id"]
    st0 = client.post(f"{API}/sessions/{sid}/stations").json()["id"]
    st1 = client.post(f"{API}/sessions/{sid}/stations").json()["id"]
    ids = []
    for station in (st0, st1, st1):
        r = client.post(
            f"{API}/captures",
            files=_capture_files(),
            data={"session_id": sid, "station_id": station},
        )
        assert r.status_code == 201, r.text
        assert r.json()["part_id"] == part_id  # from the session
        ids.append(r.json()["id"])
    elsewhere = client.post(f"{API}/captures", files=_capture_files())  # in no session
    assert elsewhere.status_code == 201

    got = client.get(f"{API}/sessions/{sid}/captures").json()
    assert got["count"] == 3 and {c["id"] for c in got["data"]} == set(ids)
    assert all(c["session_id"] == sid for c in got["data"])
    of_st1 = client.get(f"{API}/sessions/{sid}/captures", params={"station_id": st1}).json()
    assert of_st1["count"] == 2 and {c["station_id"] for c in of_st1["data"]} == {st1}
    paged = client.get(f"{API}/sessions/{sid}/captures", params={"limit": 2}).json()
    assert paged["count"] == 3 and len(paged["data"]) == 2

    empty = _new_session(client)["id"]
    assert client.get(f"{API}/sessions/{empty}/captures").json() == {"data": [], "count": 0}


# -- stitch results ---------------------------------------------------------------------


def _register_artifact(client: TestClient, data: bytes) -> str:
    info = ArtifactInfo(hashlib.sha256(data).hexdigest(), len(data))
    with _db(client) as db:
        digest = crud.register_artifact(db, info=info, media_type="application/json").digest
        db.commit()
    return digest


def test_stitch_is_404_until_stitched_then_the_newest_result(client: TestClient) -> None:
    part_id = _part(client)
    sid = _new_session(client, part_id=part_id)["id"]
    before = _problem(client.get(f"{API}/sessions/{sid}/stitch"), 404)
    assert before["detail"] == f"session {sid} has not been stitched yet"

    digests = [_register_artifact(client, f'{{"run": {i}}}'.encode()) for i in range(2)]
    with _db(client) as db:
        old = crud.create_stitch_result(
            db,
            session_id=sid,
            artifact_digest=digests[0],
            summary={"links": 1},
            created_at=datetime.fromisoformat("2025-03-01T08:00:00+00:00"),
        )
        new = crud.create_stitch_result(
            db, session_id=sid, artifact_digest=digests[1], summary={"links": 2, "method": "best"}
        )
        db.commit()
        old_id, new_id = old.id, new.id

    latest = client.get(f"{API}/sessions/{sid}/stitch")
    assert latest.status_code == 200, latest.text
    body = latest.json()
    assert body["id"] == new_id and body["artifact_digest"] == digests[1]
    assert body["summary"] == {"links": 2, "method": "best"}
    assert (body["session_id"], body["part_id"], body["job_id"]) == (sid, part_id, None)
    assert set(body) == {
        "id",
        "session_id",
        "part_id",
        "job_id",
        "artifact_digest",
        "summary",
        "created_at",
    }
    first = client.get(f"{API}/stitch-results/{old_id}").json()
    assert first["artifact_digest"] == digests[0] and first["summary"] == {"links": 1}
    assert client.get(f"{API}/stitch-results/{new_id}").json() == body


# -- unknown ids and bad input ----------------------------------------------------------

UNKNOWN_GETS = [
    f"/sessions/{UNKNOWN}",
    f"/sessions/{UNKNOWN}/stations",
    f"/sessions/{UNKNOWN}/captures",
    f"/sessions/{UNKNOWN}/stitch",
    f"/stations/{UNKNOWN}",
    f"/stitch-results/{UNKNOWN}",
]


@pytest.mark.parametrize("path", UNKNOWN_GETS)
def test_unknown_ids_are_404_naming_the_id(client: TestClient, path: str) -> None:
    body = _problem(client.get(f"{API}{path}"), 404)
    assert UNKNOWN in body["detail"] and "not been stitched" not in body["detail"]


@pytest.mark.parametrize("path", [f"/sessions/{UNKNOWN}/finish", f"/sessions/{UNKNOWN}/stations"])
def test_writes_to_an_unknown_session_are_404(client: TestClient, path: str) -> None:
    assert UNKNOWN in _problem(client.post(f"{API}{path}"), 404)["detail"]
    assert _count(client, "stations") == 0


NUL = "a\x00b"
BAD_BODIES = [
    ("/sessions", {"operator": NUL}, "body.operator", "NUL"),
    ("/sessions", {"notes": NUL}, "body.notes", "NUL"),
    ("/sessions", {"part_id": NUL}, "body.part_id", "NUL"),
    ("/sessions", {"operator": "o" * 129}, "body.operator", "at most 128 characters"),
    ("/sessions", {"notes": "n" * 10_001}, "body.notes", "at most 10000 characters"),
    ("/sessions", {"part_id": "p" * 33}, "body.part_id", "at most 32 characters"),
    ("/sessions/{sid}/stations", {"scene": NUL}, "body.scene", "NUL"),
    ("/sessions/{sid}/stations", {"sim_station": NUL}, "body.sim_station", "NUL"),
    ("/sessions/{sid}/stations", {"scene": "s" * 129}, "body.scene", "at most 128 characters"),
    ("/sessions/{sid}/stations", {"sim_station": ""}, "body.sim_station", "at least 1"),
    ("/sessions/{sid}/stations", {"index": -1}, "body.index", "greater than or equal to 0"),
    ("/sessions/{sid}/stations", {"index": 2**31}, "body.index", "less than or equal"),
    ("/sessions/{sid}/stations", {"index": "first"}, "body.index", "integer"),
]


@pytest.mark.parametrize(("path", "body", "loc", "msg"), BAD_BODIES)
def test_bad_bodies_are_422_naming_the_field(
    client: TestClient, path: str, body: dict[str, Any], loc: str, msg: str
) -> None:
    sid = _new_session(client)["id"]
    sessions = _count(client, "inspection_sessions")
    problem = _problem(client.post(API + path.format(sid=sid), json=body), 422)
    assert [e["loc"] for e in problem["errors"]] == [loc]
    assert msg in problem["errors"][0]["msg"]
    assert _count(client, "inspection_sessions") == sessions and _count(client, "stations") == 0


def test_strings_of_exactly_the_column_length_are_stored(client: TestClient) -> None:
    s = _new_session(client, operator="o" * 128, notes="n" * 10_000)
    assert client.get(f"{API}/sessions/{s['id']}").json()["operator"] == "o" * 128
    st = client.post(f"{API}/sessions/{s['id']}/stations", json={"scene": "s" * 128})
    assert st.status_code == 201 and st.json()["scene"] == "s" * 128


BAD_URLS = [
    ("/sessions?part_id=a%00b", "query.part_id"),
    (f"/sessions?part_id={'p' * 33}", "query.part_id"),
    ("/sessions?offset=-1", "query.offset"),
    (f"/sessions?offset={2**63}", "query.offset"),
    ("/sessions?limit=0", "query.limit"),
    ("/sessions?limit=1001", "query.limit"),
    ("/sessions/a%00b", "path.session_id"),
    (f"/sessions/{'s' * 33}", "path.session_id"),
    ("/sessions/a%00b/stations", "path.session_id"),
    ("/sessions/a%00b/captures", "path.session_id"),
    (f"/sessions/{UNKNOWN}/captures?station_id=a%00b", "query.station_id"),
    ("/sessions/a%00b/stitch", "path.session_id"),
    ("/stations/a%00b", "path.station_id"),
    (f"/stitch-results/{'r' * 33}", "path.stitch_id"),
]


@pytest.mark.parametrize(("url", "loc"), BAD_URLS)
def test_bad_paths_and_queries_are_422(client: TestClient, url: str, loc: str) -> None:
    problem = _problem(client.get(API + url), 422)
    assert [e["loc"] for e in problem["errors"]] == [loc]
