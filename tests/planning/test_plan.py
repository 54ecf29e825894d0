"""make_plan end to end, plan.json, the CLI command and hull_section ground truth."""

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


def test_hull_section_station_0_against_truth(tmp_path: Path) -> None:
    sim_capture = pytest.importorskip("sim.capture")
    import open3d as o3d
    import trimesh

    from backend.perception.capture import load_capture
    from backend.perception.roi import Roi, rectangle

    cap_sim = sim_capture.capture_station("hull_section", 0, distance=1.0)
    sim_capture.write_capture(cap_sim, tmp_path / "hs")
    cap = load_capture(tmp_path / "hs")
    Z = float(np.median(cap.depth_m[cap.depth_m > 0]))
    f = cap.intrinsics.K[0, 0]
    w, h = 1.0 * f / Z, 0.5 * f / Z  # about 1.0 m × 0.5 m of surface
    roi = Roi((rectangle(640 - w / 2, 360 - h / 2, 640 + w / 2, 360 + h / 2),))
    p = make_plan(cap, roi)
    mesh = trimesh.load_mesh(tmp_path / "hs" / "truth" / "part_base.ply", process=False)
    rs = o3d.t.geometry.RaycastingScene()
    rs.add_triangles(
        o3d.core.Tensor(mesh.vertices.astype(np.float32)),
        o3d.core.Tensor(mesh.faces.astype(np.uint32)),
    )
    pts = p.raster.points
    d = rs.compute_distance(o3d.core.Tensor(pts.astype(np.float32))).numpy()
    depth = (pts - cap.T_base_camera[:3, 3]) @ cap.T_base_camera[:3, 2]
    s = sigma_z(depth, f)
    print(
        f"hull_section st0: {len(pts)} waypoints, {p.meta['n_lines']} lines, "
        f"distance to truth [mm] median {1e3 * np.median(d):.2f} p95 {1e3 * np.percentile(d, 95):.2f} "
        f"max {1e3 * d.max():.2f}, 3σ {1e3 * 3 * s.min():.2f}-{1e3 * 3 * s.max():.2f}; "
        f"timings {p.timings_ms}; approach error: {p.meta['approach_error']}"
    )
    assert np.all(d <= 3 * s)
