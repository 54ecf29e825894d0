"""Acceptance against simulated ground truth (issue 5): hull ROI at 30 mm/s, CFRP C-scans, twin.

The plans are ground-truth rasters (``sim.cell.truth_raster_plan``: a test fixture planned
on the true surface), so what is measured is the controller, the recording and the maps.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from backend.reconstruction import distance_to_mesh, write_scan_dir
from sim.structure import DefectKind

from .conftest import Run, run_scan, scan_rows

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def hull(tmp_path_factory: pytest.TempPathFactory) -> tuple[Run, object]:
    run = run_scan(
        "hull_section", 0, center=[4.1, 2.0, -0.62], size=(0.24, 0.12), spacing=0.02, speed=0.03
    )
    out = write_scan_dir(run.result, tmp_path_factory.mktemp("hull"))
    return run, out


def test_hull_contact_force_and_normality(hull: tuple[Run, object]) -> None:
    run, out = hull
    r = run.result
    assert r.completed and r.reached.all()
    tel = r.recorder.telemetry()
    m = scan_rows(run)
    p = tel["T_base_tcp"][m, :3, 3]
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    truth_contact = np.array([t.in_contact for t in run.truth])[m]
    held = seg[truth_contact[1:] & truth_contact[:-1]].sum() / seg.sum()
    assert held >= 0.98
    f = -tel["wrench"][m, 2]
    assert abs(f.mean() - 50.0) <= 1.0 and f.std() <= 5.0
    z = tel["T_base_tcp"][m, :3, 2]
    n_true = run.cell.true_normals_base(p)
    err = np.degrees(np.arccos(np.clip(-(z * n_true).sum(axis=1), -1.0, 1.0)))
    assert np.percentile(err, 95) <= 3.0
    assert out.summary["probe_offset_std_mm"] <= 0.5  # type: ignore[attr-defined]


def test_hull_roi_coverage(hull: tuple[Run, object]) -> None:
    run, _ = hull
    cell = run.cell
    tel = run.result.recorder.telemetry()
    path = tel["T_base_tcp"][scan_rows(run) & tel["contact"], :3, 3]
    part = cell.world.part
    roi = run.plan_doc["roi"]
    T_pf = np.asarray(roi["T_part_frame"])
    a, b = roi["size_m"]
    g = np.stack(np.meshgrid(np.linspace(-a / 2, a / 2, 49), np.linspace(-b / 2, b / 2, 25)), -1)
    truth_base = cell.to_part(np.zeros((0, 3)))  # shape check of the helper
    assert truth_base.shape == (0, 3)
    pts_part = part.lift(T_pf, g.reshape(-1, 2))
    T_bp = cell.T_base_part
    pts = pts_part @ T_bp[:3, :3].T + T_bp[:3, 3]
    d, _ = cKDTree(path).query(pts)
    half_face = 0.5 * float(min(cell.tool.probe_face_size))
    assert (d <= half_face).mean() >= 0.97


def test_hull_twin_matches_true_surface(hull: tuple[Run, object]) -> None:
    run, out = hull
    twin = out.twin  # type: ignore[attr-defined]
    assert twin is not None
    scanned = twin.layers["scanned"] > 0.5
    assert scanned.sum() > 200
    d = distance_to_mesh(np.asarray(twin.mesh.vertices)[scanned], run.cell.mesh_base)
    assert np.sqrt(np.mean(d**2)) <= 0.5e-3
    for name in ("twin.ply", "twin.glb", "telemetry.npz", "summary.json", "friction.png"):
        assert Path(out.files[name]).stat().st_size > 0  # type: ignore[attr-defined]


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
    assert iou >= 0.5, f"IoU {iou:.2f}"
    # Struts: the bonded strut takes sound out of the back-wall echo.
    clear = measured & ~truth & np.isfinite(bw)
    on, off = bw[clear & strut], bw[clear & ~strut]
    assert on.size > 20 and off.size > 20
    assert np.median(on) < 0.7 * np.median(off)
