"""The README workflow with the real planner: capture → plan → scan, run as planned.

The scan starts where the capture was taken, follows the planned approach and transfers
(no teleport: no control period moves a joint faster than its speed limit), keeps every
configuration in the joint ranges; a plan without an approach, or made at another
station, is refused with a clear error and nothing written.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from backend.cli.plan import register as register_plan
from backend.cli.scan import register as register_scan
from backend.robot import UR10E

pytestmark = pytest.mark.slow

sim_cli = pytest.importorskip("sim.cli")


def _app() -> typer.Typer:
    app = typer.Typer()
    register_plan(app)
    register_scan(app)
    app.add_typer(sim_cli.app, name="sim")
    return app


@pytest.fixture(scope="module")
def planned(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, dict]:  # type: ignore[type-arg]
    d = tmp_path_factory.mktemp("workflow")
    app = _app()
    cap = d / "cap"
    res = CliRunner().invoke(
        app, ["sim", "capture", "--scene", "hull_section", "--station", "0", "--out", str(cap)]
    )
    assert res.exit_code == 0, res.output
    # two bands of the hull 60 px (≈ 4 cm) apart: the planner joins them by a transfer
    roi = d / "roi.json"
    bands = [
        [[520, 250], [660, 250], [660, 290], [520, 290]],
        [[520, 350], [660, 350], [660, 390], [520, 390]],
    ]
    roi.write_text(json.dumps({"polygons": bands}))
    plan = d / "plan.json"
    res = CliRunner().invoke(
        app, ["plan", "--capture", str(cap), "--roi", str(roi), "--out", str(plan)]
    )
    assert res.exit_code == 0, res.output
    return cap, plan, json.loads(plan.read_text())


def test_scan_runs_the_plan_from_the_capture_configuration(
    planned: tuple[Path, Path, dict],  # type: ignore[type-arg]
    tmp_path: Path,
) -> None:
    cap, plan, doc = planned
    assert doc["transfers"], "the two bands need a transfer"
    out = tmp_path / "scan"
    args = ["scan", "--scene", "hull_section", "--station", "0", "--plan", str(plan)]
    res = CliRunner().invoke(_app(), [*args, "--out", str(out)])
    assert res.exit_code == 0, res.output
    tel = np.load(out / "telemetry.npz")
    q = tel["q"]
    q_cap = np.asarray(json.loads((cap / "camera.json").read_text())["joint_positions"])
    # where the capture was taken, then no jump: every period within the joint speeds
    assert np.abs(q[0] - q_cap).max() < 1e-4
    dt = np.diff(tel["t"])
    assert np.all(np.abs(np.diff(q, axis=0)) <= UR10E.v_max * dt[:, None] * 1.001 + 1e-9)
    assert np.all(q >= UR10E.q_min - 1e-9) and np.all(q <= UR10E.q_max + 1e-9)
    # the approach ends at the planned standoff configuration, the transfers run as planned
    stages = tel["stage"]
    ap_end = np.nonzero(stages == 0)[0][-1]
    assert np.abs(q[ap_end] - np.asarray(doc["approach"]["path"][-1])).max() < 2e-3
    transfer_rows = np.nonzero(stages == 4)[0]
    assert transfer_rows.size
    for t in doc["transfers"]:
        # the arm passed through every vertex of the transfer's joint path
        for v in np.asarray(t["path"]):
            assert np.abs(q[transfer_rows] - v).max(axis=1).min() < 2e-3
    # in contact the tool keeps the planned yaw (what the planner checked)
    scan = stages == 3
    x = tel["T_base_tcp"][scan, :3, 0]
    z = tel["T_base_tcp"][scan, :3, 2]
    xp = np.asarray(doc["tool_poses"])[tel["waypoint"][scan], :3, 0]
    xp = xp - np.einsum("ij,ij->i", xp, z)[:, None] * z
    xp /= np.linalg.norm(xp, axis=1, keepdims=True)
    yaw = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", x, xp), -1.0, 1.0)))
    print(f"yaw from the plan in contact: p95 {np.percentile(yaw, 95):.2f}°, max {yaw.max():.2f}°")
    assert yaw.max() < 3.0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["completed"] and summary["coverage_fraction"] == 1.0


def test_scan_refuses_a_plan_from_another_station(
    planned: tuple[Path, Path, dict],  # type: ignore[type-arg]
    tmp_path: Path,
) -> None:
    _, plan, _ = planned
    out = tmp_path / "scan"
    res = CliRunner().invoke(
        _app(),
        [
            "scan",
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
    assert res.exit_code == 2
    assert "made for station 0, not 1" in res.output
    assert not out.exists()


def test_scan_refuses_a_plan_without_an_approach(
    planned: tuple[Path, Path, dict],  # type: ignore[type-arg]
    tmp_path: Path,
) -> None:
    _, _, doc = planned
    bad = tmp_path / "plan.json"
    bad.write_text(
        json.dumps({**doc, "approach": None, "meta": {**doc["meta"], "approach_error": "blocked"}})
    )
    out = tmp_path / "scan"
    res = CliRunner().invoke(
        _app(),
        [
            "scan",
            "--scene",
            "hull_section",
            "--station",
            "0",
            "--plan",
            str(bad),
            "--out",
            str(out),
        ],
    )
    assert res.exit_code == 2
    assert "no approach from the capture configuration (blocked)" in res.output
    assert not out.exists()
