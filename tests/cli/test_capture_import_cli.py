"""``hullscan capture import`` on recordings written from a simulated capture."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

sim_capture = pytest.importorskip("sim.capture")

from backend.cli.main import app  # noqa: E402
from backend.perception import Capture, load_capture  # noqa: E402
from tests.formats.recording_helpers import pose_json, write_recording  # noqa: E402


@pytest.fixture(scope="module")
def original(tmp_path_factory: pytest.TempPathFactory) -> Capture:
    folder = tmp_path_factory.mktemp("simulated") / "capture"
    sim_capture.write_capture(sim_capture.capture_station("hull_section", 0), folder)
    return load_capture(folder)


def _run(bag: Path, pose: str, out: Path) -> tuple[int, str, str]:
    (bag.parent.parent / "pose.json").write_text(pose)
    args = ["capture", "import", str(bag), "--robot-pose", str(bag.parent.parent / "pose.json")]
    result = CliRunner().invoke(app, [*args, "--out", str(out)])
    return result.exit_code, result.stdout, result.stderr


def test_import_writes_the_capture_folder(original: Capture, tmp_path: Path) -> None:
    bag = write_recording(tmp_path / "rec", original)
    out = tmp_path / "cap"
    code, stdout, stderr = _run(bag, pose_json(original, "joints"), out)
    assert code == 0, stderr
    assert stdout.strip() == f"wrote capture {out}"
    assert sorted(p.name for p in out.iterdir()) == ["camera.json", "depth.png", "rgb.png"]
    got = load_capture(out)
    np.testing.assert_array_equal(got.rgb, original.rgb)
    np.testing.assert_array_equal(got.intrinsics.K, original.intrinsics.K)
    np.testing.assert_allclose(got.T_base_camera, original.T_base_camera, atol=1e-12)
    valid = original.depth_m > 0
    np.testing.assert_array_equal(got.depth_m > 0, valid)
    err = np.abs(got.depth_m[valid].astype(np.float64) - original.depth_m[valid]).max()
    assert err <= 0.5e-3 + 1e-6  # 16UC1 holds whole millimetres


def test_a_recording_without_depth_fails_clearly_and_writes_nothing(
    original: Capture, tmp_path: Path
) -> None:
    bag = write_recording(tmp_path / "rec", original, depth=None)
    out = tmp_path / "cap"
    code, stdout, stderr = _run(bag, pose_json(original, "joints"), out)
    assert code == 2
    assert stderr.startswith("error: the recording has no depth image (16UC1/32FC1) topic"), stderr
    assert "/camera/camera/color/image_raw" in stderr  # the topics it does have
    assert stdout == ""
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pose.json", "rec"]  # no partial folder


def test_a_bad_pose_fails_clearly_and_writes_nothing(original: Capture, tmp_path: Path) -> None:
    bag = write_recording(tmp_path / "rec", original)
    out = tmp_path / "cap"
    code, _, stderr = _run(bag, "[0, -1.5, 4, 0, 0, 0]", out)
    assert code == 2
    assert "elbow_joint = 4 rad lies outside its range" in stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pose.json", "rec"]
