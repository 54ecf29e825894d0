"""make_plan end to end, plan.json and the CLI command (hull_section: test_hull_section.py)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import typer
from PIL import Image
from typer.testing import CliRunner

from backend.cli.plan import register
from backend.perception.capture import Capture
from backend.planning.plan import make_plan
from backend.robot import RobotModel
from tests.perception.synthetic import distance_to_part, sigma_z
from tests.planning.conftest import HullCase


def write_capture_dir(cap: Capture, d: Path) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    Image.fromarray(cap.rgb).save(d / "rgb.png")
    Image.fromarray(np.round(cap.depth_m / 1e-4).astype(np.uint16)).save(d / "depth.png")
    (d / "camera.json").write_text(
        json.dumps(
            {
                "width": cap.intrinsics.width,
                "height": cap.intrinsics.height,
                "K": cap.intrinsics.K.tolist(),
                "depth_scale": 1e-4,
                "T_base_camera": cap.T_base_camera.tolist(),
                "T_base_flange": None if cap.T_base_flange is None else cap.T_base_flange.tolist(),
                "joint_positions": None
                if cap.joint_positions is None
                else cap.joint_positions.tolist(),
                "scene": "synthetic_hull",
            }
        )
    )
    return d


@pytest.fixture(scope="module")
def plan(hull_case: HullCase):  # type: ignore[no-untyped-def]
    return make_plan(hull_case.capture, hull_case.roi)


def test_plan_document(plan, hull_case: HullCase) -> None:  # type: ignore[no-untyped-def]
    doc = json.loads(json.dumps(plan.to_dict()))
    n = len(doc["waypoints"])
    assert n == len(doc["tool_poses"]) == len(doc["joint_path"]) > 500
    assert doc["strategy"] == "longest"
    assert {"p", "n", "segment"} <= set(doc["waypoints"][0])
    assert doc["candidates"] and {"gen_count", "cost"} <= set(doc["candidates"][0])
    assert set(doc["timings_ms"]) >= {
        "cloud",
        "raster",
        "collision_model",
        "cspace",
        "approach",
        "total",
    }
    print("timings_ms", doc["timings_ms"])
    # the approach runs from the capture configuration to the first waypoint's configuration
    ap = doc["approach"]
    assert np.allclose(ap["path"][0], hull_case.capture.joint_positions)
    assert np.allclose(ap["path"][-1], doc["joint_path"][0])
    assert ap["times"][-1] > 0
    # tool poses are the FK of the joint path
    model = RobotModel("cw_probe")
    for k in (0, n // 2, n - 1):
        assert np.allclose(
            model.frame_pose(doc["joint_path"][k], "tcp"), doc["tool_poses"][k], atol=1e-6
        )
    p = np.array([w["p"] for w in doc["waypoints"]])
    assert np.all(distance_to_part(hull_case.scene, p) < 3 * sigma_z(1.2))


def test_cli_writes_plan(hull_case: HullCase, tmp_path: Path) -> None:
    cap_dir = write_capture_dir(hull_case.capture, tmp_path / "cap")
    roi = tmp_path / "roi.json"
    roi.write_text(json.dumps(hull_case.roi.to_json()))
    app = typer.Typer()
    register(app)

    @app.command("noop")
    def _noop() -> None:  # a second command keeps typer from collapsing the group
        pass

    out = tmp_path / "plan.json"
    res = CliRunner().invoke(
        app,
        [
            "plan",
            "--capture",
            str(cap_dir),
            "--roi",
            str(roi),
            "--out",
            str(out),
            "--strategy",
            "closest",
            "--spacing",
            "0.03",
        ],
    )
    assert res.exit_code == 0, res.output
    doc = json.loads(out.read_text())
    assert doc["strategy"] == "closest" and doc["options"]["spacing_m"] == 0.03
    bad = tmp_path / "bad.json"
    bad.write_text('{"polygons": [[[0, 0], [1, 1]]]}')
    res = CliRunner().invoke(
        app, ["plan", "--capture", str(cap_dir), "--roi", str(bad), "--out", str(out)]
    )
    assert res.exit_code == 2
    assert "polygon 0 has 2 vertices" in res.output
