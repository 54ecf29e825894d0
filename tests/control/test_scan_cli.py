"""`hullscan scan` writes a scan directory from a plan file."""

from __future__ import annotations

import json
from pathlib import Path

import typer
from typer.testing import CliRunner

from backend.cli.scan import register
from sim.cell import build_cell
from sim.truth_plan import truth_raster_plan


def test_scan_cli_writes_the_scan_directory(tmp_path: Path) -> None:
    cell = build_cell("cfrp_plate", 0)
    doc = truth_raster_plan(
        cell, center_part=[-0.3, -0.1, 0.0], size_m=(0.04, 0.02), spacing_m=0.02
    )
    plan = tmp_path / "plan.json"
    plan.write_text(json.dumps(doc))
    app = typer.Typer()
    register(app)

    @app.callback()
    def _root() -> None:  # a group, so the command is addressed by name as under `hullscan`
        pass

    out = tmp_path / "scan"
    args = [
        "scan",
        "--scene",
        "cfrp_plate",
        "--station",
        "0",
        "--plan",
        str(plan),
        "--out",
        str(out),
    ]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["completed"] and abs(summary["force_mean_n"] - 50.0) < 1.0
    for name in ("telemetry.npz", "cscan_amplitude.png", "friction.png", "twin.ply", "twin.glb"):
        assert (out / name).stat().st_size > 0
    bad = CliRunner().invoke(app, [*args[:-2], "--out", str(out), "--speed", "0.5"])
    assert bad.exit_code == 2 and "--speed" in bad.output
    missing = CliRunner().invoke(
        app,
        ["scan", "--scene", "cfrp_plate", "--plan", str(tmp_path / "no.json"), "--out", str(out)],
    )
    assert missing.exit_code == 2 and "cannot read plan" in missing.output
