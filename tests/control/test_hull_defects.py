"""hull_section's defects found where the scene put them, through the whole pipeline.

Each defect (two back-drilled squares 2 and 5 mm from the surface, a delamination 4 mm deep)
is scanned from the station whose base is nearest it: a capture looking at it, an operator
region of about 0.22 × 0.22 m of surface around it, the real planner, the MuJoCo scan, the
filled C-scans and the indications. Against the scene's ground truth: the thickness map
reads the remaining wall over the defect (±0.5 mm), the indications lie on it (centres
within 15 mm, areas within 30 %) and nowhere else.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from backend.core.transforms import transform_points
from backend.reconstruction import write_scan_dir
from bench.station_plan import plan_station_roi
from sim.cell import build_cell
from sim.scene import load_scene

from .conftest import run_plan

pytestmark = pytest.mark.slow

SCENE = "hull_section"


def _nearest_station(k: int) -> tuple[int, np.ndarray]:
    """The station nearest defect ``k`` and the defect's centre in its base frame."""
    scene = load_scene(SCENE)
    cell = build_cell(SCENE, 0)
    c_part = cell.world.part.defects[k].patch.T_part_patch[:3, 3]
    bases = [np.asarray(st.pose.matrix())[:3, 3] for st in scene.stations]
    i = int(np.argmin([np.linalg.norm(b - c_part) for b in bases]))
    T_base_part = np.linalg.inv(np.asarray(scene.stations[i].pose.matrix()))
    return i, transform_points(T_base_part, c_part[None])[0]


@pytest.fixture(scope="module", params=[0, 1, 2], ids=["drilled2mm", "drilled5mm", "delam4mm"])
def scanned(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Any:
    k = int(request.param)
    station, c_base = _nearest_station(k)
    planned = plan_station_roi(SCENE, station, (0.22, 0.22), look_at=c_base)
    run = run_plan(SCENE, station, planned.plan, speed=0.04)
    material = run.cell.world.part.material.name
    out = write_scan_dir(run.result, tmp_path_factory.mktemp(f"hull{k}"), material=material)
    return k, station, run, out


def test_each_defect_is_found_at_its_place_size_and_depth(scanned: Any) -> None:
    k, station, run, out = scanned
    d = run.cell.world.part.defects[k]
    c = transform_points(run.cell.T_base_part, d.patch.T_part_patch[:3, 3][None])[0]
    g = next(lay.grid for lay in out.layers if lay.kind == "thickness")
    x, y = g.cell_centers()
    X, Y = np.meshgrid(x, y)
    pp = run.cell.to_part(out.frame.to_3d(np.column_stack([X.ravel(), Y.ravel()])))
    inside = d.patch.contains(pp).reshape(X.shape)
    scanned_cells = np.isfinite(g.image)
    # the region held it: measured 0.944 of the delamination's cells at orientation gain
    # 0.15 (0.95 and more at the earlier 0.5), the others 1.0
    assert (inside & scanned_cells).sum() >= 0.94 * inside.sum() > 0
    true_area = float(inside.sum()) * g.cell_m**2
    over = np.nanmedian(g.image[inside & scanned_cells])
    print(
        f"defect {k} ({d.kind.name}) from station {station}: thickness over it {over * 1e3:.2f} mm "
        f"(true {d.depth_m * 1e3:.1f}), completed {run.result.completed}"
    )
    assert abs(over - d.depth_m) < 0.5e-3
    inds = json.loads((Path(out.directory) / "indications.json").read_text())["indications"]
    assert "thickness" in {i["map"] for i in inds}
    for ind in inds:
        err = float(np.linalg.norm(np.asarray(ind["p"]) - c))
        print(
            f"  {ind['map']}: centre {err * 1e3:.1f} mm, area ratio "
            f"{ind['area_m2'] / true_area:.3f}, remaining {ind['remaining_thickness_m'] * 1e3:.2f} mm"
        )
        assert err < 0.015  # none elsewhere: every indication is this defect
        assert ind["area_m2"] == pytest.approx(true_area, rel=0.3)
        assert abs(ind["depth_m"] - d.depth_m) < 0.5e-3
        assert abs(ind["remaining_thickness_m"] - d.depth_m) < 0.5e-3
