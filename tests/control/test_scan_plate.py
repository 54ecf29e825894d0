"""Closed loop on the flat CFRP plate (MuJoCo cell): couple → 50 N → traverse lines → telemetry."""

from __future__ import annotations

import numpy as np
import pytest

from .conftest import Run, run_scan, scan_rows, truth_contact, truth_force


@pytest.fixture(scope="module")
def plate() -> Run:
    return run_scan("cfrp_plate", 0, center=[-0.3, -0.1, 0.0], size=(0.08, 0.04), spacing=0.02)


def test_plate_scan_completes_and_holds_the_force(plate: Run) -> None:
    r = plate.result
    assert r.completed and r.stop_reason is None
    assert r.reached.all()
    tel = r.recorder.telemetry()
    m = scan_rows(plate)
    f = -tel["wrench"][m, 2]
    assert abs(f.mean() - 50.0) < 1.0
    assert f.std() < 2.0
    truth_f = truth_force(plate)[m]
    assert abs(truth_f.mean() - 50.0) < 1.0  # the ground truth agrees with the F/T
    assert tel["contact"][m].all() and truth_contact(plate)[m].all()


def test_plate_path_follows_the_waypoints(plate: Run) -> None:
    tel = plate.result.recorder.telemetry()
    m = scan_rows(plate)
    p = tel["T_base_tcp"][m, :3, 3]
    wp = plate.result.plan.points_base
    # Every waypoint was passed within the stop radius + one period of travel ...
    from scipy.spatial import cKDTree

    d, _ = cKDTree(p).query(wp)
    assert d.max() < 1.5e-3
    # ... and the tool was never far from the planned line between them.
    k = 40
    dense = wp[:-1, None] + np.linspace(0, 1, k)[None, :, None] * np.diff(wp, axis=0)[:, None]
    d2, _ = cKDTree(dense.reshape(-1, 3)).query(p)
    assert d2.max() < 3e-3
    # The scan speed is the requested 30 mm/s while travelling.
    v = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(tel["t"][m])
    assert np.median(v) == pytest.approx(0.03, rel=0.05)


def test_plate_telemetry_shapes(plate: Run) -> None:
    tel = plate.result.recorder.telemetry()
    n = len(tel["t"])
    assert tel["q"].shape == (n, 6) and tel["T_base_tcp"].shape == (n, 4, 4)
    assert tel["wrench"].shape == (n, 6) and tel["contact"].dtype == bool
    assert np.all(np.diff(tel["t"]) > 0)
    assert np.allclose(np.diff(tel["t"]), 0.002)
    asc = plate.result.recorder.ascan_arrays()
    assert len(asc["samples"]) > 20  # every 3 mm of a 200 mm path
    gaps = np.linalg.norm(np.diff(asc["T_base_tcp"][:, :3, 3], axis=0), axis=1)
    assert np.median(gaps) == pytest.approx(0.003, abs=2e-4)
