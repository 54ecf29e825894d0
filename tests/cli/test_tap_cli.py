"""``hullscan tap`` and ``hullscan plan --tool``: bad input is refused with exit 2, nothing written."""

from __future__ import annotations

import json
from pathlib import Path

import typer
from typer.testing import CliRunner

from backend.cli import plan as plan_cli
from backend.cli import tap as tap_cli


def _app() -> typer.Typer:
    app = typer.Typer()
    tap_cli.register(app)
    plan_cli.register(app)
    return app


def _plan_doc(tool: str, step: float) -> dict[str, object]:
    """A minimal version-1 plan with the options a planner writes."""
    return {
        "options": {"tool": tool, "spacing_m": 0.05, "step_m": step},
        "waypoints": [
            {"p": [0.9, 0.0, 0.3], "n": [-1.0, 0.0, 0.0], "segment": 0},
            {"p": [0.9, 0.02, 0.3], "n": [-1.0, 0.0, 0.0], "segment": 0},
        ],
    }


def test_tap_refuses_a_ut_probe_plan(tmp_path: Path) -> None:
    plan = tmp_path / "plan.json"
    plan.write_text(json.dumps(_plan_doc("cw_probe", 0.02)))
    out = tmp_path / "out"
    r = CliRunner().invoke(
        _app(), ["tap", "--scene", "hull_section", "--plan", str(plan), "--out", str(out)]
    )
    assert r.exit_code == 2, r.output
    assert "made for the tool 'cw_probe', not the tap tester" in r.output
    assert not out.exists()


def test_tap_refuses_a_grid_finer_than_the_tapper(tmp_path: Path) -> None:
    plan = tmp_path / "plan.json"
    plan.write_text(json.dumps(_plan_doc("tap_tester", 0.005)))
    out = tmp_path / "out"
    r = CliRunner().invoke(
        _app(), ["tap", "--scene", "hull_section", "--plan", str(plan), "--out", str(out)]
    )
    assert r.exit_code == 2, r.output
    assert "finer than the tapper footprint 12 mm" in r.output
    assert not out.exists()


def test_plan_refuses_a_tap_grid_finer_than_the_tapper(tmp_path: Path) -> None:
    out = tmp_path / "plan.json"
    r = CliRunner().invoke(
        _app(),
        [
            "plan",
            "--capture",
            str(tmp_path),
            "--roi",
            str(tmp_path / "roi.json"),
            "--out",
            str(out),
            "--tool",
            "tap_tester",
            "--spacing",
            "0.05",
            "--step",
            "0.01",
        ],
    )
    assert r.exit_code == 2, r.output
    assert "step_m 10.0 mm is finer than the tapper footprint" in r.output
    assert not out.exists()


def test_plan_then_tap_on_hull_section(tmp_path: Path) -> None:
    """The issue's command pair on a small region at the 2 mm square (station 1)."""
    import numpy as np

    from backend.core.transforms import transform_points
    from backend.perception import load_capture
    from backend.perception.roi import rectangle
    from sim.capture import capture_station, write_capture
    from sim.scene import load_scene

    scene = load_scene("hull_section")
    T_base_part = np.linalg.inv(np.asarray(scene.stations[1].pose.matrix()))
    c = transform_points(T_base_part, np.array([[5.0, 1.6, -0.80]]))[0]
    cap_dir = tmp_path / "cap"
    write_capture(capture_station(scene, 1, look_at=c, distance=1.0), cap_dir)
    cap = load_capture(cap_dir)
    z = float(np.median(cap.depth_m[cap.depth_m > 0]))
    f = float(cap.intrinsics.K[0, 0])
    cu, cv = cap.intrinsics.width / 2, cap.intrinsics.height / 2
    du, dv = 0.05 * f / z, 0.03 * f / z  # about 0.1 × 0.06 m of surface
    poly = rectangle(cu - du, cv - dv, cu + du, cv + dv)
    roi = tmp_path / "roi.json"
    roi.write_text(json.dumps({"polygons": [np.asarray(poly).tolist()]}))
    plan = tmp_path / "plan.json"
    args = ["plan", "--capture", str(cap_dir), "--roi", str(roi), "--out", str(plan)]
    args += ["--tool", "tap_tester", "--spacing", "0.05", "--step", "0.02"]
    r = CliRunner().invoke(_app(), args)
    assert r.exit_code == 0, r.output
    doc = json.loads(plan.read_text())
    assert doc["options"]["tool"] == "tap_tester" and len(doc["waypoints"]) >= 4
    out = tmp_path / "taps"
    r = CliRunner().invoke(
        _app(),
        [
            "tap",
            "--scene",
            "hull_section",
            "--station",
            "1",
            "--plan",
            str(plan),
            "--out",
            str(out),
        ],
    )
    assert r.exit_code == 0, r.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["completed"] and summary["n_taps"] == len(doc["waypoints"])
    assert (out / "taps.npz").exists() and (out / "indications.json").exists()
