"""UT products of real cfrp_plate scans against the scene: indications, struts, regate.

Ground-truth rasters (``sim.truth_plan``) over each delamination of cfrp_plate, across a
bonded strut; ``write_scan_dir`` with the plate's material, then ``regate_scan_dir``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from backend.core.transforms import transform_points
from backend.ndt import Gate, NdtError
from backend.reconstruction import regate_scan_dir, write_scan_dir
from tests.control.conftest import run_scan

pytestmark = pytest.mark.slow

CENTRES = {0: [-0.25, 0.1, 0.0], 1: [0.26, -0.05, 0.0]}


@pytest.fixture(scope="module", params=[0, 1])
def scan(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Any:
    k = int(request.param)
    run = run_scan("cfrp_plate", k, center=CENTRES[k], size=(0.16, 0.12), spacing=0.01)
    out = write_scan_dir(run.result, tmp_path_factory.mktemp(f"cfrp{k}"), material="CFRP")
    return k, run, out


def _truth(run: Any, out: Any, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    g = next(lay.grid for lay in out.layers if lay.kind == "thickness")
    x, y = g.cell_centers()
    X, Y = np.meshgrid(x, y)
    pp = run.cell.to_part(out.frame.to_3d(np.column_stack([X.ravel(), Y.ravel()])))
    pp[:, 2] = 0.0
    d = run.cell.world.part.defects[k]
    inside = d.patch.contains(pp).reshape(X.shape)
    strut = run.cell.world.part.internal(pp)[0].reshape(X.shape) > 0.5
    c = transform_points(run.cell.T_base_part, d.patch.T_part_patch[:3, 3][None])[0]
    return inside, strut, c, d.depth_m


def test_delamination_found_struts_shown_not_called(scan: Any) -> None:
    k, run, out = scan
    inside, strut, c, depth = _truth(run, out, k)
    doc = json.loads((out.directory / "indications.json").read_text())
    assert doc["frame"] == "base" and doc["gates"]["material"] == "CFRP"
    inds = doc["indications"]
    cell = out.layers[0].grid.cell_m
    true_area = float(inside.sum()) * cell * cell
    for ind in inds:
        err = np.linalg.norm(np.asarray(ind["p"]) - c)
        print(
            f"cfrp {k} {ind['map']}: centre {err * 1e3:.1f} mm, area ratio "
            f"{ind['area_m2'] / true_area:.3f}, depth {ind['depth_m'] * 1e3:.3f} mm "
            f"(true {depth * 1e3:.1f}), {ind['amplitude_fsh']:.0f} %FSH"
        )
        assert err < 0.015  # none elsewhere: every indication is this delamination
        assert ind["area_m2"] == pytest.approx(true_area, rel=0.3)
        assert abs(ind["depth_m"] - depth) < 0.5e-3
    assert {ind["map"] for ind in inds} == {"thickness", "amplitude"} and len(inds) == 2
    # The struts show in the back-wall map (sound leaks into them) but call nothing.
    bw = next(lay.grid for lay in out.layers if lay.kind == "backwall").image
    clear = np.isfinite(bw) & ~inside
    assert (clear & strut).sum() > 20
    print(
        f"back wall on/off strut {np.median(bw[clear & strut]):.1f} / {np.median(bw[clear & ~strut]):.1f} %FSH"
    )
    assert np.median(bw[clear & strut]) < 0.7 * np.median(bw[clear & ~strut])
    assert abs(np.median(bw[clear & ~strut]) - 80.0) < 5.0
    # The twin carries the maps and the indication.
    assert out.twin is not None and np.nanmax(out.twin.layers["indication"]) >= 1


def test_regate_remakes_the_maps_from_the_stored_ascans(scan: Any) -> None:
    k, run, out = scan
    d: Path = out.directory
    before = np.load(d / "cscan_thickness.npz")["image"]
    gates = json.loads((d / "gates.json").read_text())
    assert gates["velocity_m_s"] == 2950.0
    # A thickness gate that ends before the 7 mm back wall (4.75 us) leaves the delamination.
    from backend.ndt import GateSet

    gs = GateSet.from_dict({k_: v for k_, v in gates.items() if k_ in GateSet.__dataclass_fields__})
    res = regate_scan_dir(d, gates=gs.with_gates(thickness=Gate(0.6e-6, 3.8e-6, 40.0)))
    after = np.load(d / "cscan_thickness.npz")
    assert json.loads(str(after["gates"]))["thickness"]["width_s"] == 3.8e-6
    inside, _, _, depth = _truth(run, out, k)
    img = after["image"]
    assert np.nanmax(np.abs(img[inside & np.isfinite(img)] - depth)) < 0.5e-3
    assert np.isnan(img[~inside & np.isfinite(before)]).mean() > 0.9
    assert res.outputs.material == "CFRP"
    with pytest.raises(NdtError, match="outside the A-scan window"):
        regate_scan_dir(d, gates=GateSet(defect=Gate(1e-6, 60e-6)))
    with pytest.raises(NdtError, match="unknown material 'wood'"):
        regate_scan_dir(d, material="wood")


def test_hullscan_regate_rewrites_a_scan_directory(scan: Any, tmp_path: Path) -> None:
    import shutil

    from typer.testing import CliRunner

    from backend.cli.main import app

    _, _, out = scan
    a, b = tmp_path / "a", tmp_path / "b"
    shutil.copytree(out.directory, a)
    shutil.copytree(out.directory, b)
    regate_scan_dir(a, material="CFRP")  # the automatic gates, the recorded material
    res = CliRunner().invoke(app, ["regate", "--scan", str(b), "--material", "GFRP"])
    assert res.exit_code == 0, res.output
    assert "material GFRP" in res.output and "indication" in res.output
    ta = np.load(a / "cscan_thickness.npz")["image"]
    tb = np.load(b / "cscan_thickness.npz")["image"]
    np.testing.assert_allclose(tb, ta * 2700.0 / 2950.0, rtol=1e-9, equal_nan=True)
    assert json.loads((b / "gates.json").read_text())["material"] == "GFRP"
    # the scan's own gates.json, edited: re-applied as it is but for the changed gate
    doc = json.loads((b / "gates.json").read_text())
    doc["thickness"]["width_s"] = 3.8e-6
    (tmp_path / "edited.json").write_text(json.dumps(doc))
    ok = CliRunner().invoke(
        app, ["regate", "--scan", str(b), "--gates", str(tmp_path / "edited.json")]
    )
    assert ok.exit_code == 0, ok.output
    after = json.loads((b / "gates.json").read_text())
    assert after["thickness"]["width_s"] == 3.8e-6 and after["gain_db"] == doc["gain_db"]
    (tmp_path / "bad.json").write_text('{"defect": {"start_s": 1e-6, "width_s": 6e-5}}')
    bad = CliRunner().invoke(
        app, ["regate", "--scan", str(b), "--gates", str(tmp_path / "bad.json")]
    )
    assert bad.exit_code == 2 and "outside the A-scan window" in bad.output
    missing = CliRunner().invoke(app, ["regate", "--scan", str(tmp_path / "none")])
    assert missing.exit_code == 2 and "no ascans.npz" in missing.output
