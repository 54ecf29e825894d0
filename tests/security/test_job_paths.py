"""Job params name ids and registered names only: every path is a 422 at submission, no job row.

Issue 13, item 2. Before: ``scan.plan``, ``sim.capture.scene`` / ``scan.scene``,
``plan.capture_dir`` and ``plan.options.tool`` were paths the worker opened (``/etc/shadow``
and ``../../etc/passwd`` were parsed, ``scene=/dev/zero`` read until memory ran out). Every
request here goes through the REST API of a real app; an audit hook records every file the
process opens while a request is handled, so "refused" also means "never opened".
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import sqlalchemy as sa
from fastapi import FastAPI
from fastapi.testclient import TestClient

from backend.api import create_app
from backend.core.settings import Settings
from backend.db.migrate import upgrade
from backend.jobs import registered_kinds
from backend.jobs.kinds_sim import builtin_scene_names, load_builtin_scene
from backend.jobs.references import TOOL_NAMES
from backend.robot.tool import BUILTIN_TOOLS, TOOLS_DIR

REPO = Path(__file__).resolve().parents[2]
SCENE_YAML = str(REPO / "sim" / "scenes" / "cfrp_plate.yaml")
TOOL_YAML = str(TOOLS_DIR / "cw_probe.yaml")
BAD = ["/etc/passwd", "../../etc/passwd", "/dev/zero", SCENE_YAML, TOOL_YAML]
"""What the review submitted: system files, a traversal, an endless device, real YAML files."""

ID = "0123456789abcdef0123456789abcdef"
ROI = {"polygons": [[[0, 0], [10, 0], [10, 10]]]}
VALID: dict[str, dict[str, Any]] = {
    "sim.capture": {"scene": "cfrp_plate"},
    "scan": {"scene": "cfrp_plate", "plan_id": ID},
    "tap": {"scene": "cfrp_plate", "plan_id": ID},
    "plan": {"capture_id": ID, "roi": ROI},
    "stitch": {"session_id": ID, "code_size_m": 0.1212},
    "hull_twin": {"session_id": ID},
}
"""Params each kind accepts; every case below changes exactly one of them."""

PATH_PARAMS = [
    ("sim.capture", ("scene",)),
    ("sim.capture", ("part_id",)),
    ("sim.capture", ("session_id",)),
    ("sim.capture", ("station_id",)),
    ("scan", ("scene",)),
    ("scan", ("plan_id",)),
    ("scan", ("plan",)),  # removed: was a plan.json path, plan id or digest
    ("scan", ("part_id",)),
    ("scan", ("session_id",)),
    ("scan", ("station_id",)),
    ("tap", ("scene",)),
    ("tap", ("plan_id",)),
    ("tap", ("part_id",)),
    ("tap", ("session_id",)),
    ("tap", ("station_id",)),
    ("plan", ("capture_id",)),
    ("plan", ("capture_dir",)),  # removed: was a capture directory
    ("plan", ("options", "tool")),
    ("stitch", ("session_id",)),
    ("hull_twin", ("session_id",)),
]
"""Every param of every kind that did or could name a file (``stitch`` and
``selftest.sleep`` have none: see :func:`test_no_kind_has_a_free_string_param`)."""

FREE_TEXT = {
    ("sim.capture", "marker"): "a QR payload, drawn into the simulated image",
}
"""String params without an enum or pattern, and why none of them is ever a file name."""

# -- an audit hook: which files were opened while a request was handled ------------------------

_opened: list[str] = []
_recording: list[bool] = [False]


def _audit(event: str, args: tuple[Any, ...]) -> None:
    if _recording[0] and event == "open" and isinstance(args[0], str | bytes | Path):
        _opened.append(str(args[0]))


sys.addaudithook(_audit)  # cannot be removed: it records only while _recording[0] is set


def post_recording(client: TestClient, url: str, body: dict[str, Any]) -> tuple[Any, list[str]]:
    """``POST url`` with ``body``; the response and every file opened meanwhile."""
    _opened.clear()
    _recording[0] = True
    try:
        r = client.post(url, json=body)
    finally:
        _recording[0] = False
    return r, list(_opened)


# -- the app ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    tmp = tmp_path_factory.mktemp("paths")
    url = f"sqlite:///{tmp / 'hullscan.db'}"
    upgrade(url)
    app = create_app(Settings(data_dir=tmp, database_url=url), start_jobs=False)
    with TestClient(app, raise_server_exceptions=False) as c:
        yield c


def job_count(client: TestClient) -> int:
    app: FastAPI = client.app  # type: ignore[assignment]
    with app.state.services.session_factory() as s:
        return int(s.scalar(sa.text("SELECT count(*) FROM jobs")))


def with_value(params: dict[str, Any], path: tuple[str, ...], value: str) -> dict[str, Any]:
    """A copy of ``params`` with ``value`` at ``path`` (nested objects created as needed)."""
    out = {k: dict(v) if isinstance(v, dict) else v for k, v in params.items()}
    node = out
    for key in path[:-1]:
        node = node.setdefault(key, {})
    node[path[-1]] = value
    return out


def assert_refused(r: Any, opened: list[str], loc: str, value: str) -> None:
    assert r.status_code == 422, r.text
    assert r.headers["content-type"] == "application/problem+json"
    assert [e["loc"] for e in r.json()["errors"]] == [loc], r.text
    assert "root:" not in r.text  # nothing of /etc/passwd came back
    hits = [p for p in opened if Path(value).name in p and not p.endswith(".py")]
    assert not hits, f"{value} was opened while validating: {hits}"


# -- tests ------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", sorted(VALID))
def test_the_valid_params_are_accepted(client: TestClient, kind: str) -> None:
    """The control: each case below differs from these in exactly the one bad param."""
    before = job_count(client)
    r = client.post("/api/v1/jobs", json={"kind": kind, "params": VALID[kind]})
    assert r.status_code == 201, r.text
    assert job_count(client) == before + 1


@pytest.mark.parametrize("value", BAD)
@pytest.mark.parametrize(("kind", "path"), PATH_PARAMS)
def test_a_path_in_any_param_is_422_and_no_job(
    client: TestClient, kind: str, path: tuple[str, ...], value: str
) -> None:
    before = job_count(client)
    body = {"kind": kind, "params": with_value(VALID[kind], path, value)}
    r, opened = post_recording(client, "/api/v1/jobs", body)
    assert_refused(r, opened, ".".join(("params", *path)), value)
    assert job_count(client) == before


@pytest.mark.parametrize("value", BAD)
def test_a_path_as_simulated_scene_is_422_and_no_job(client: TestClient, value: str) -> None:
    before = job_count(client)
    r, opened = post_recording(client, "/api/v1/captures/simulate", {"scene": value})
    assert_refused(r, opened, "params.scene", value)
    assert job_count(client) == before


def test_the_messages_list_what_is_valid(client: TestClient) -> None:
    body = {"kind": "sim.capture", "params": {"scene": "/etc/passwd"}}
    detail = client.post("/api/v1/jobs", json=body).json()["detail"]
    assert "built-in scenes: " + ", ".join(builtin_scene_names()) in detail
    params = with_value(VALID["plan"], ("options", "tool"), "/etc/passwd")
    detail = client.post("/api/v1/jobs", json={"kind": "plan", "params": params}).json()["detail"]
    assert "built-in tools: cw_probe, tap_tester" in detail
    assert TOOL_NAMES == BUILTIN_TOOLS  # the names a job may give are the robot's built-ins
    params = with_value(VALID["scan"], ("plan_id",), "/etc/passwd")
    detail = client.post("/api/v1/jobs", json={"kind": "scan", "params": params}).json()["detail"]
    assert "32 lowercase hex characters" in detail


def test_no_kind_has_a_free_string_param(client: TestClient) -> None:
    """Every string param of every registered kind is an enum, an id pattern or listed in
    :data:`FREE_TEXT`; so a new path-like param fails here until it names ids or names."""
    kinds = client.get("/api/v1/jobs/kinds").json()["data"]
    assert {k["name"] for k in kinds} == {k.name for k in registered_kinds()}
    assert {k for k, _ in PATH_PARAMS} | {k for k, _ in FREE_TEXT} <= {k["name"] for k in kinds}
    found = []
    for kind in kinds:
        schema = kind["params_schema"]
        for name, prop in _string_props(schema, schema.get("$defs", {})):
            if (kind["name"], name) in FREE_TEXT:
                continue
            if not {"enum", "pattern", "const"} & set(prop):
                found.append(f"{kind['name']}.{name}")
    assert not found, f"free string params (could name a file): {found}"


def _string_props(schema: dict[str, Any], defs: dict[str, Any]) -> Iterator[tuple[str, Any]]:
    """``(dotted name, schema)`` of every string-typed property, through $refs and anyOf."""
    for name, prop in schema.get("properties", {}).items():
        for alt in prop.get("anyOf", [prop]):
            if "$ref" in alt:
                ref = defs[alt["$ref"].rsplit("/", 1)[-1]]
                yield from ((f"{name}.{n}", p) for n, p in _string_props(ref, defs))
            elif alt.get("type") == "string":
                yield name, alt


def test_a_builtin_scene_is_read_from_the_listing_not_the_working_directory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "cfrp_plate").write_text("not: [a scene")
    monkeypatch.chdir(tmp_path)
    assert load_builtin_scene("cfrp_plate").name == "cfrp_plate"
