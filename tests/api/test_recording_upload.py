"""Uploading a ROS 2 RealSense recording (``POST /api/v1/captures/import``).

The recordings are written in the test from a simulated ``hull_section`` capture
(tests/formats/recording_helpers.py). An upload must store the capture that
``hullscan capture import`` writes from the same recording and pose, byte for byte, with the
simulator's depth, intrinsics and pose; every bad input must be a documented 4xx problem that
leaves no capture row, no artifact row and no file in the store.
"""

from __future__ import annotations

import io
import json
import tempfile
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import sqlalchemy as sa
from fastapi import FastAPI
from fastapi.testclient import TestClient
from typer.testing import CliRunner

sim_capture = pytest.importorskip("sim.capture")

from backend.api import create_app  # noqa: E402
from backend.cli.main import app as cli  # noqa: E402
from backend.core.settings import Settings  # noqa: E402
from backend.db.migrate import upgrade  # noqa: E402
from backend.perception import Capture, load_capture  # noqa: E402
from tests.formats.recording_helpers import pose_json, write_recording  # noqa: E402
from tests.security.test_auth import OPERATOR, REVIEWER, auth_settings  # noqa: E402

PROBLEM = "application/problem+json"
ROUTE = "/api/v1/captures/import"
LIMIT = 20_000_000
"""``max_upload_bytes`` of the service [bytes]: above a three-frame 1280 x 720 recording."""


@dataclass(frozen=True)
class Recorded:
    capture: Capture  # the simulated capture the recordings were made from
    bag: Path  # a good recording
    no_depth: Path
    no_info: Path
    cli_out: Path  # what `hullscan capture import` wrote from ``bag``
    pose: str  # the robot pose (joints and the path to them) as JSON


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Recorded:
    root = tmp_path_factory.mktemp("recordings")
    sim_capture.write_capture(sim_capture.capture_station("hull_section", 0), root / "sim")
    cap = load_capture(root / "sim")
    pose = pose_json(cap, "path")
    (root / "pose.json").write_text(pose)
    bag = write_recording(root / "rec", cap)
    args = ["capture", "import", str(bag), "--robot-pose", str(root / "pose.json")]
    result = CliRunner().invoke(cli, [*args, "--out", str(root / "cli")])
    assert result.exit_code == 0, result.output
    return Recorded(
        capture=cap,
        bag=bag,
        no_depth=write_recording(root / "no_depth", cap, depth=None),
        no_info=write_recording(root / "no_info", cap, info=False),
        cli_out=root / "cli",
        pose=pose,
    )


def _app(settings: Settings) -> FastAPI:
    return create_app(settings, start_jobs=False)


@pytest.fixture
def settings(db_url: str, tmp_path: Path) -> Settings:
    upgrade(db_url)
    return auth_settings(tmp_path).model_copy(
        update={"database_url": db_url, "max_upload_bytes": LIMIT}
    )


@pytest.fixture
def client(settings: Settings) -> Iterator[TestClient]:
    with TestClient(_app(settings)) as c:
        c.headers["Authorization"] = f"Bearer {OPERATOR}"
        yield c


def _upload(
    client: TestClient, bag: Path, pose: str, *, name: str | None = None, **data: str
) -> Any:
    files = {"recording": (name or bag.name, bag.read_bytes(), "application/octet-stream")}
    return client.post(ROUTE, files=files, data={"robot_pose": pose, **data})


def _count(client: TestClient, table: str) -> int:
    services = client.app.state.services  # type: ignore[attr-defined]
    with services.session_factory() as s:
        return int(s.scalar(sa.text(f"SELECT count(*) FROM {table}")))


def _stored_files(client: TestClient) -> list[Path]:
    root = Path(client.app.state.services.store.root)  # type: ignore[attr-defined]
    return [p for p in root.rglob("*") if p.is_file() and ".tmp" not in p.parts]


def _temporary_folders() -> set[str]:
    return {p.name for p in Path(tempfile.gettempdir()).glob("hullscan-recording-*")}


def _nothing_stored(client: TestClient) -> None:
    assert _count(client, "captures") == 0 and _count(client, "artifacts") == 0
    assert not _stored_files(client)


def test_an_uploaded_recording_is_the_capture_the_cli_imports(
    client: TestClient, recorded: Recorded
) -> None:
    before = _temporary_folders()
    r = _upload(client, recorded.bag, recorded.pose)
    assert r.status_code == 201, r.text
    row = r.json()
    assert row["source"] == "upload" and row["created_by"] == "alice"
    store = client.app.state.services.store  # type: ignore[attr-defined]
    for name, digest in (("rgb.png", row["rgb_digest"]), ("depth.png", row["depth_digest"])):
        assert store.path(digest).read_bytes() == (recorded.cli_out / name).read_bytes(), name
    z = client.get(f"/api/v1/captures/{row['id']}/files.zip")
    assert z.status_code == 200
    with zipfile.ZipFile(io.BytesIO(z.content)) as zf:
        for name in ("rgb.png", "depth.png", "camera.json"):
            assert zf.read(name) == (recorded.cli_out / name).read_bytes(), name
    assert _temporary_folders() <= before  # the import's folder is gone

    # and that capture is the simulated one: intrinsics and pose exactly, depth to 16UC1's mm
    cap, got = recorded.capture, load_capture(recorded.cli_out)
    K = cap.intrinsics.K
    intr = row["intrinsics"]
    assert (intr["width"], intr["height"]) == (cap.intrinsics.width, cap.intrinsics.height)
    assert [intr["fx"], intr["fy"], intr["cx"], intr["cy"]] == [
        K[0, 0],
        K[1, 1],
        K[0, 2],
        K[1, 2],
    ]
    np.testing.assert_allclose(row["T_base_camera"], cap.T_base_camera, atol=1e-12)
    assert cap.T_base_flange is not None and cap.joint_positions is not None
    np.testing.assert_allclose(row["T_base_flange"], cap.T_base_flange, atol=1e-12)
    assert row["joint_positions"] == cap.joint_positions.tolist()
    valid = cap.depth_m > 0
    np.testing.assert_array_equal(got.depth_m > 0, valid)
    err = np.abs(got.depth_m[valid].astype(np.float64) - cap.depth_m[valid]).max()
    assert err <= 0.5e-3 + 1e-6  # 16UC1 holds whole millimetres
    np.testing.assert_array_equal(got.rgb, cap.rgb)
    assert row["depth_scale_m"] == pytest.approx(1e-4, rel=1e-12)


def test_a_camera_pose_matrix_and_a_later_frame_are_imported(
    client: TestClient, recorded: Recorded
) -> None:
    cap = recorded.capture
    r = _upload(client, recorded.bag, pose_json(cap, "matrix"), time_s="0.06")
    assert r.status_code == 201, r.text
    row = r.json()
    np.testing.assert_allclose(row["T_base_camera"], cap.T_base_camera, atol=1e-12)
    assert row["joint_positions"] is None and row["T_base_flange"] is None
    store = client.app.state.services.store  # type: ignore[attr-defined]
    camera = json.loads(store.path(row["intrinsics"]["camera_json_digest"]).read_bytes())
    assert camera["recording_time_s"] == pytest.approx(2 * 33_333_333 / 1e9, abs=1e-9)
    assert camera["source"] == recorded.bag.name


@pytest.mark.parametrize(
    ("case", "field", "message"),
    [
        ("no_depth", "topics.depth", "the recording has no depth image"),
        ("no_info", "topics.camera_info", "the recording has no camera_info topic"),
        ("not_a_recording", "recording", "cannot read 'rec.db3'"),
        ("a_bag", "recording", "'rec.bag' is not a ROS 2 recording"),
        ("pose_not_json", "robot_pose", "robot pose is not JSON"),
        ("pose_out_of_range", "robot_pose.joint_positions", "elbow_joint = 4 rad lies outside"),
        ("no_such_topic", "topics.depth", "no depth topic '/nope'"),
        ("time_outside", "time_s", "lies outside the recording"),
    ],
)
def test_bad_input_is_a_422_naming_it_and_stores_nothing(
    client: TestClient, recorded: Recorded, tmp_path: Path, case: str, field: str, message: str
) -> None:
    junk = tmp_path / "rec.db3"
    junk.write_bytes(np.random.default_rng(3).bytes(50_000))
    bag, pose, name, data = recorded.bag, recorded.pose, None, {}
    if case in ("no_depth", "no_info"):
        bag = getattr(recorded, case)
    elif case == "not_a_recording":
        bag = junk
    elif case == "a_bag":  # refused by its name, before it is read
        bag, name = junk, "rec.bag"
    elif case == "pose_not_json":  # the pose is read first: the junk is never opened
        bag, pose = junk, "{"
    elif case == "pose_out_of_range":
        bag, pose = junk, "[0, -1.5, 4, 0, 0, 0]"
    elif case == "no_such_topic":
        data = {"depth_topic": "/nope"}
    elif case == "time_outside":
        data = {"time_s": "5"}
    before = _temporary_folders()
    r = _upload(client, bag, pose, name=name, **data)
    assert r.status_code == 422, r.text
    assert r.headers["content-type"] == PROBLEM
    body = r.json()
    assert message in body["detail"], body
    assert body["errors"][0]["loc"] == field
    assert tempfile.gettempdir() not in r.text  # the server's folders are never shown
    _nothing_stored(client)
    assert _temporary_folders() <= before


def test_an_unknown_part_is_404_and_stores_nothing(client: TestClient, recorded: Recorded) -> None:
    r = _upload(client, recorded.bag, recorded.pose, part_id="0" * 32)
    assert r.status_code == 404 and r.headers["content-type"] == PROBLEM
    _nothing_stored(client)


def test_anonymous_and_reviewer_uploads_are_refused(client: TestClient, recorded: Recorded) -> None:
    for token, status in ((None, 401), ("no-such-token", 401), (REVIEWER, 403)):
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        files = {"recording": (recorded.bag.name, recorded.bag.read_bytes())}
        if token is None:
            del client.headers["Authorization"]
        r = client.post(ROUTE, files=files, data={"robot_pose": recorded.pose}, headers=headers)
        client.headers["Authorization"] = f"Bearer {OPERATOR}"
        assert r.status_code == status, (token, r.text)
        assert r.headers["content-type"] == PROBLEM
    _nothing_stored(client)


def test_a_recording_over_the_upload_limit_is_413(
    settings: Settings, recorded: Recorded, tmp_path: Path
) -> None:
    small = settings.model_copy(update={"max_upload_bytes": 100_000})
    with TestClient(_app(small)) as client:
        client.headers["Authorization"] = f"Bearer {OPERATOR}"
        # declared larger than the parts may take together: refused before it is read
        r = _upload(client, recorded.bag, recorded.pose)
        assert r.status_code == 413 and r.headers["content-type"] == PROBLEM
        # within the body's allowance (the pose's share is unused), over the file's limit
        big = tmp_path / "big.db3"
        big.write_bytes(b"\0" * 150_000)
        r = _upload(client, big, recorded.pose)
        assert r.status_code == 413, r.text
        assert "recording is larger than the upload limit of 100000 bytes" in r.json()["detail"]
        _nothing_stored(client)


def test_the_route_documents_its_problems(settings: Settings) -> None:
    doc = _app(settings).openapi()
    op = doc["paths"][ROUTE]["post"]
    assert {"401", "403", "404", "409", "413", "422"} <= set(op["responses"])
    for status, response in op["responses"].items():
        if status.startswith("4"):
            assert set(response["content"]) == {PROBLEM}, status
