"""Acceptance against simulated ground truth (issue 5) on the MuJoCo cell.

hull_section station 0: a simulated capture, an operator ROI of 0.3 × 0.15 m of surface and
the real planner (``backend.planning.make_plan``) make the plan; it runs at 30 mm/s. The
full 1.0 × 0.5 m ROI runs in ``bench/scan.py`` (too slow for the suite). cfrp_plate: the
delaminations are scanned with ground-truth rasters (``sim.truth_plan.truth_raster_plan``, a
test fixture) centred on them; the C-scans are compared with their true footprints.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from backend.reconstruction import distance_to_mesh, write_scan_dir
from bench.station_plan import plan_station_roi
from sim.scan_truth import roi_true_surface, truth_metrics
from sim.structure import DefectKind

from .conftest import Run, run_plan, run_scan

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def hull(tmp_path_factory: pytest.TempPathFactory) -> tuple[Run, Any, dict[str, float]]:
    planned = plan_station_roi("hull_section", 0, (0.3, 0.15))
    assert planned.plan["meta"]["n_rejected"] == 0
    run = run_plan("hull_section", 0, planned.plan, speed=0.03)
    out = write_scan_dir(run.result, tmp_path_factory.mktemp("hull"))
    roi = roi_true_surface(run.cell, planned.capture, planned.roi_polygon_px)
    m = truth_metrics(run.cell, run.result.recorder.telemetry(), run.truth, roi)
    print("hull_section acceptance (0.3 x 0.15 m ROI, real planner):", m, out.summary)
    return run, out, m


def test_hull_contact_force_and_normality(hull: tuple[Run, Any, dict[str, float]]) -> None:
    run, out, m = hull
    r = run.result
    assert r.completed and r.reached.all()
    assert m["path_length_m"] > 2.0
    assert m["contact_held_fraction"] >= 0.98
    assert abs(m["force_true_mean_n"] - 50.0) <= 1.0 and m["force_true_std_n"] <= 5.0
    assert abs(m["force_ft_mean_n"] - 50.0) <= 1.0 and m["force_ft_std_n"] <= 5.0
    assert m["normal_error_true_deg_p95"] <= 3.0
    assert 0.0 < out.summary["probe_offset_std_mm"] <= 0.5


def test_hull_probe_offset_is_the_true_couplant_film(
    hull: tuple[Run, Any, dict[str, float]],
) -> None:
    """The front-wall offset of each A-scan is the film the cell put under the beam."""
    run, out, _ = hull
    poses = run.result.recorder.ascan_arrays()["T_base_tcp"]
    w = run.cell.probe.sim._weights
    true = np.array([np.average(run.cell.probe.film_at(T), weights=w) for T in poses])
    meas = out.ut.offset_m
    ok = np.isfinite(meas)
    assert ok.mean() > 0.98
    err = meas[ok] - true[ok]
    print(
        f"offset - true film: median {np.median(err) * 1e6:.1f} um, p95 |.| "
        f"{np.percentile(np.abs(err), 95) * 1e6:.1f} um; true film std {true.std() * 1e3:.3f} mm"
    )
    assert np.percentile(np.abs(err), 95) < 30e-6
    assert abs(meas[ok].std() - true[ok].std()) < 0.2 * true[ok].std() + 5e-6


def test_hull_roi_coverage(hull: tuple[Run, Any, dict[str, float]]) -> None:
    _, _, m = hull
    assert m["roi_points"] > 1000
    assert m["roi_covered_fraction"] >= 0.97


def test_hull_twin_matches_true_surface(hull: tuple[Run, Any, dict[str, float]]) -> None:
    run, out, _ = hull
    twin = out.twin
    assert twin is not None
    scanned = twin.layers["scanned"] > 0.5
    assert scanned.sum() > 200
    d = distance_to_mesh(np.asarray(twin.mesh.vertices)[scanned], run.cell.mesh_base)
    rms = float(np.sqrt(np.mean(d**2)))
    print(f"twin RMS {rms * 1e3:.3f} mm over {scanned.sum()} vertices")
    assert rms <= 0.5e-3
    for name in ("twin.ply", "twin.glb", "telemetry.npz", "summary.json", "friction.png"):
        assert Path(out.files[name]).stat().st_size > 0


def _truth_mask(run: Run, out: object, kind_index: int) -> tuple[np.ndarray, np.ndarray]:
    """True footprint of a defect and the strut mask on the C-scan grid's cells."""
    cell = run.cell
    layer = next(lay for lay in out.layers if lay.kind == "amplitude")  # type: ignore[attr-defined]
    x, y = layer.grid.cell_centers()
    X, Y = np.meshgrid(x, y)
    p3 = out.frame.to_3d(np.column_stack([X.ravel(), Y.ravel()]))  # type: ignore[attr-defined]
    pp = cell.to_part(p3)
    pp[:, 2] = 0.0  # the plate's top face is z = 0 in the part frame
    defect = cell.world.part.defects[kind_index]
    inside = defect.patch.contains(pp).reshape(X.shape)
    strut, _ = cell.world.part.internal(pp)
    return inside, strut.reshape(X.shape) > 0.5


@pytest.mark.parametrize(
    ("station", "defect", "center"), [(0, 0, [-0.25, 0.1, 0.0]), (1, 1, [0.26, -0.05, 0.0])]
)
def test_cfrp_delaminations_and_struts_in_cscan(
    tmp_path: Path, station: int, defect: int, center: list[float]
) -> None:
    run = run_scan("cfrp_plate", station, center=center, size=(0.14, 0.1), spacing=0.005)
    assert run.result.completed
    out = write_scan_dir(run.result, tmp_path, twin=False)
    assert run.cell.world.part.defects[defect].kind == DefectKind.delamination
    amp = next(lay for lay in out.layers if lay.kind == "amplitude").grid.image
    bw = next(lay for lay in out.layers if lay.kind == "backwall").grid.image
    truth, strut = _truth_mask(run, out, defect)
    measured = np.isfinite(amp)
    found = measured & (amp > 0.5 * np.nanmax(amp))
    t = measured & truth
    iou = (found & t).sum() / (found | t).sum()
    print(f"cfrp_plate station {station} delamination {defect}: IoU {iou:.3f}")
    assert iou >= 0.5, f"IoU {iou:.2f}"
    # Struts: the bonded strut takes sound out of the back-wall echo.
    clear = measured & ~truth & np.isfinite(bw)
    on, off = bw[clear & strut], bw[clear & ~strut]
    assert on.size > 20 and off.size > 20
    print(f"strut back-wall median {np.median(on):.3f} vs {np.median(off):.3f} elsewhere")
    assert np.median(on) < 0.7 * np.median(off)
