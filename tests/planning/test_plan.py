"""make_plan end to end, plan.json and the CLI command (hull_section: test_hull_section.py)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
import typer
from PIL import Image
from typer.testing import CliRunner

from backend.cli.plan import register
from backend.formats import PlanDocument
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
    PlanDocument.model_validate(doc)  # the document model every reader uses
    assert doc["version"] == 2 and doc["meta"]["approach_error"] is None
    # the approach runs from the capture configuration to the standoff above waypoint 0
    ap = doc["approach"]
    model = RobotModel("cw_probe")
    assert np.allclose(ap["path"][0], hull_case.capture.joint_positions)
    T_up = np.asarray(doc["tool_poses"][0])
    T_up[:3, 3] -= ap["standoff_m"] * T_up[:3, 2]
    assert np.allclose(model.frame_pose(ap["path"][-1], "tcp"), T_up, atol=1e-6)
    assert ap["times"][-1] > 0
    assert doc["meta"]["planned_fraction"] > 0.97
    est = doc["meta"]["estimated_duration_s"]
    length = np.linalg.norm(np.diff([w["p"] for w in doc["waypoints"]], axis=0), axis=1).sum()
    assert est["sweeps_s"] <= length / 0.03 + 1e-6
    assert est["total_s"] == pytest.approx(est["approach_s"] + est["sweeps_s"] + est["transfers_s"])
    # tool poses are the FK of the joint path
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
    # lines 30 mm apart with a 25 mm aperture leave strips between them unscanned
    assert 0.8 < doc["meta"]["planned_fraction"] < 0.97
    # what the operator reads: share of the region, rejections, the estimated duration
    assert re.search(r"planned \d+\.\d % of the region", res.output)
    assert "rejected 0 waypoints" in res.output
    assert "estimated scan:" in res.output and "at 30 mm/s" in res.output
    # a region that selects nothing of the image: a clear error, nothing written
    out.unlink()
    off = tmp_path / "off.json"
    off.write_text('{"polygons": [[[2000, 2000], [2100, 2000], [2100, 2100]]]}')
    res = CliRunner().invoke(
        app, ["plan", "--capture", str(cap_dir), "--roi", str(off), "--out", str(out)]
    )
    assert res.exit_code == 2
    assert "selects no pixel" in res.output and "nothing written" in res.output
    assert not out.exists()
    bad = tmp_path / "bad.json"
    bad.write_text('{"polygons": [[[0, 0], [1, 1]]]}')
    res = CliRunner().invoke(
        app, ["plan", "--capture", str(cap_dir), "--roi", str(bad), "--out", str(out)]
    )
    assert res.exit_code == 2
    assert "polygon 0 has 2 vertices" in res.output


def test_cli_refuses_a_plan_below_the_minimum_coverage(tmp_path: Path) -> None:
    from tests.perception.synthetic import HullScene
    from tests.planning.conftest import HOLE, make_case

    # a support post in front of the hull blocks part of the region (thesis Fig. 4.12)
    case = make_case(HullScene(holes=[HOLE], post=(1.02, -0.05, 0.04, 0.12)))
    cap_dir = write_capture_dir(case.capture, tmp_path / "cap")
    roi = tmp_path / "roi.json"
    roi.write_text(json.dumps(case.roi.to_json()))
    app = typer.Typer()
    register(app)

    @app.command("noop")
    def _noop() -> None:
        pass

    out = tmp_path / "plan.json"
    args = ["plan", "--capture", str(cap_dir), "--roi", str(roi), "--out", str(out)]
    res = CliRunner().invoke(app, [*args, "--min-coverage", "0.999"])
    assert res.exit_code == 1, res.output
    assert "below --min-coverage" in res.output and "collision" in res.output
    assert not out.exists()
    res = CliRunner().invoke(app, [*args, "--min-coverage", "0.5"])
    assert res.exit_code == 0, res.output
    assert out.exists() and "rejected" in res.output and "collision" in res.output
