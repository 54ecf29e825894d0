"""Stitching hull_section's three stations from simulated captures with realistic errors."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from backend.core.transforms import invert_T
from backend.stitching import StationCapture, StitchingError, stitch_captures, stitch_document
from backend.stitching.pose_graph import LEVER_M

CODE = "hullscan:hull_section:{}"
CODE_SIZE_M = 0.12121212  # 25 modules of a 0.16 m label with its 4-module quiet zone
CODE_SHOTS = {0: ("M2", "M3"), 1: ("M2", "M3", "M4"), 2: ("M3", "M4")}
"""Per station the codes it images face-on: M2 and M4 between neighbours, M3 from all three."""
WORK_POINT = np.array([LEVER_M, 0.0, 0.0, 1.0])


def _errors(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """Position error [m] at the work point and rotation error [rad]."""
    d = (T_est - T_true) @ WORK_POINT
    R = T_est[:3, :3].T @ T_true[:3, :3]
    return float(np.linalg.norm(d)), float(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))


@pytest.fixture(scope="module")
def hull(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    from sim.capture import REALISTIC, capture_marker, capture_station, write_capture
    from sim.scene import load_scene
    from sim.world import build_world

    world = build_world(load_scene("hull_section"))
    root = tmp_path_factory.mktemp("hull")
    caps, dirs = [], []
    for k, codes in CODE_SHOTS.items():
        shots = [("work", capture_station(world, k, seed=k, errors=REALISTIC))]
        for j, code in enumerate(codes):
            shot = capture_marker(
                world,
                k,
                CODE.format(code),
                seed=10 * k + j,
                errors=REALISTIC,
                match_stations=[st for st, cs in CODE_SHOTS.items() if code in cs],
            )
            shots.append((code, shot))
        for name, c in shots:
            dirs.append(write_capture(c, root / f"s{k}_{name}"))
            caps.append(
                StationCapture(f"s{k}/{name}", str(k), c.rgb, c.depth_m, c.K, c.T_base_camera)
            )
    return {"world": world, "captures": caps, "dirs": dirs}


def _truth(world: Any, ref: str, station: str) -> np.ndarray:
    return world.T_base_cell(int(ref)) @ invert_T(world.T_base_cell(int(station)))


@pytest.mark.parametrize(
    ("method", "max_m", "max_rad"),
    # measured (2026-12-22, code shots in a view shared by the stations that see the code),
    # worst station at the work point: plane 1.39 mm / 1.21 mrad, thesis 1.56 mm / 1.57 mrad,
    # pnp 69 mm / 89 mrad (IPPE's two solutions of a face-on code are near each other in
    # reprojection, and it picks the wrong one)
    [("plane", 0.0015, 0.0013), ("thesis", 0.0017, 0.0017), ("pnp", 0.075, 0.095)],
)
def test_every_station_lands_near_its_true_pose(
    hull: dict[str, Any], method: str, max_m: float, max_rad: float
) -> None:
    result = stitch_captures(hull["captures"], code_size_m=CODE_SIZE_M, method=method)
    g = result.graph
    assert sorted(g.T_ref_base) == ["0", "1", "2"]
    errs = {s: _errors(T, _truth(hull["world"], g.reference, s)) for s, T in g.T_ref_base.items()}
    assert max(e[0] for e in errs.values()) < max_m, errs
    assert max(e[1] for e in errs.values()) < max_rad, errs
    # every code between two stations links them; M1 and M5 are seen from one station each
    assert sorted((link.a, link.b, link.marker[-2:]) for link in result.links) == [
        ("0", "1", "M2"),
        ("0", "1", "M3"),
        ("0", "2", "M3"),
        ("1", "2", "M3"),
        ("1", "2", "M4"),
    ]
    assert sum("seen from station" in n for n in result.notes) == 2
    doc = stitch_document(result)
    assert doc.unlinked == [] and doc.optimiser == "pose_graph"


def test_the_cli_writes_stitch_json(hull: dict[str, Any], tmp_path: Path) -> None:
    from backend.cli.main import app

    out = tmp_path / "stitch.json"
    args = ["stitch", "--code-size", str(CODE_SIZE_M), "--out", str(out)]
    for d in hull["dirs"]:
        args += ["--capture", str(d)]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    doc = json.loads(out.read_text())
    assert doc["format"] == "hullscan.stitch" and doc["version"] == 1
    assert {s["station"] for s in doc["stations"]} == {"0", "1", "2"}
    assert len(doc["links"]) == 5 and doc["unlinked"] == []


def test_stations_without_a_common_code_are_named(hull: dict[str, Any]) -> None:
    # Stations 0 and 2 without the M3 shots: 0 shares M2 with 1 only; drop station 1's M2.
    caps = [c for c in hull["captures"] if not c.name.endswith(("M3", "s1/M2"))]
    result = stitch_captures(caps, code_size_m=CODE_SIZE_M)
    doc = stitch_document(result)
    assert [u.stations for u in doc.unlinked] in ([["0"]], [["1", "2"]])
    assert any("M2" in n and "station 0 only" in n for n in doc.notes)


def test_bad_input_is_a_clear_error(hull: dict[str, Any]) -> None:
    caps = hull["captures"]
    with pytest.raises(StitchingError, match="no captures"):
        stitch_captures([], code_size_m=CODE_SIZE_M)
    with pytest.raises(StitchingError, match="unknown method"):
        stitch_captures(caps[:2], code_size_m=CODE_SIZE_M, method="sift")
    with pytest.raises(StitchingError, match="no code is seen from two stations"):
        stitch_captures([caps[0]], code_size_m=CODE_SIZE_M)
    blank = StationCapture(
        "blank",
        "0",
        np.full_like(caps[0].rgb, 128),
        caps[0].depth_m,
        caps[0].K,
        caps[0].T_base_camera,
    )
    result = stitch_captures([blank, *caps], code_size_m=CODE_SIZE_M)
    assert any("'blank'" in n and "no readable code" in n for n in result.notes)
