"""`hullscan csfa` on bad input: clear errors, exit code 2 (a throwaway app with the command)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from backend.cli.csfa import register


def _invoke(*args: str) -> tuple[int, str]:
    app = typer.Typer()
    register(app)

    @app.command("noop")
    def _noop() -> None:  # a second command keeps `csfa` a sub-command
        pass

    r = CliRunner().invoke(app, ["csfa", *args])
    return r.exit_code, r.output


def test_unknown_station_is_refused(tmp_path: Path) -> None:
    code, out = _invoke(
        "--scene",
        "aerofoil",
        "--station",
        "7",
        "--start-point",
        "0.8",
        "0",
        "0.21",
        "--out",
        str(tmp_path),
    )
    assert code == 2 and "station must be in 0..1, got 7" in out


def test_spacing_below_footprint_is_refused(tmp_path: Path) -> None:
    code, out = _invoke(
        "--scene",
        "aerofoil",
        "--start-point",
        "0.8",
        "0",
        "0.21",
        "--spacing",
        "0.01",
        "--out",
        str(tmp_path),
    )
    assert code == 2 and "spacing must be >= 0.025 m" in out


def test_start_needs_exactly_one_form(tmp_path: Path) -> None:
    code, out = _invoke("--scene", "aerofoil", "--out", str(tmp_path))
    assert code == 2 and "exactly one of --start-point" in out


@pytest.mark.slow
def test_start_out_of_reach_is_refused(tmp_path: Path) -> None:
    code, out = _invoke(
        "--scene", "aerofoil", "--start-point", "2.5", "0", "0.2", "--out", str(tmp_path)
    )
    assert code == 2 and "is out of reach" in out


@pytest.mark.slow
def test_start_off_the_part_is_refused(tmp_path: Path) -> None:
    code, out = _invoke(
        "--scene", "aerofoil", "--start-point", "0.8", "0", "0.40", "--out", str(tmp_path)
    )
    assert code == 2 and "is off the part" in out


@pytest.mark.slow
@pytest.mark.parametrize("motion", ["--measure-on-move", "--stop-at-points"])
def test_bowl_run_writes_the_documented_directory(tmp_path: Path, motion: str) -> None:
    code, out = _invoke(
        motion,
        "--scene",
        "bowl",
        "--start-point",
        "0.75",
        "0",
        "0.05",
        "--spacing",
        "0.08",
        "--kappa-max",
        "3",
        "--out",
        str(tmp_path),
    )
    assert code == 0, out
    s = json.loads((tmp_path / "summary.json").read_text())
    assert {"sim_time_s", "n_points", "spacing_m", "voxel_m", "stopped_because"} <= set(s)
    assert s["stopped_because"] == "complete" and s["spacing_m"] == 0.08
    d = np.load(tmp_path / "points.npz")
    n = s["n_points"]
    assert d["p"].shape == (n, 3) and d["n"].shape == (n, 3) and d["t"].shape == (n,)
    assert np.all(np.diff(d["t"]) > 0)
    assert (tmp_path / "truth" / "part_base.ply").exists()
    # measured 0.116 mm: at 80 mm spacing the fit disc (125 mm) sees the sphere's r⁴ term
    assert s["truth"]["dist_max_m"] < 2e-4
