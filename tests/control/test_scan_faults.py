"""Faults on the MuJoCo cell: a blocked laser holds the orientation; a force spike stops, retracts, keeps data."""

from __future__ import annotations

import numpy as np

from sim.faults import Faults

from .conftest import run_scan, scan_rows, truth_contact


def test_blocked_laser_holds_orientation_and_scan_continues() -> None:
    run = run_scan(
        "cfrp_plate",
        0,
        center=[-0.3, -0.1, 0.0],
        size=(0.06, 0.02),
        spacing=0.02,
        faults=Faults(blocked_lasers=(1,)),
    )
    r = run.result
    assert r.completed and r.reached.all()
    tel = r.recorder.telemetry()
    m = scan_rows(run)
    assert np.isnan(tel["laser_points"][m, 1]).all()
    # No orientation correction was commanded while a beam was missing ...
    assert np.all(tel["twist"][m, 3:] == 0.0)
    # ... so the tool kept the planned orientation and the force stayed on target.
    z = tel["T_base_tcp"][m, :3, 2]
    assert np.degrees(np.arccos(np.clip(z @ z[0], -1, 1))).max() < 0.5
    assert abs(-tel["wrench"][m, 2].mean() - 50.0) < 1.0


def test_force_spike_stops_retracts_and_keeps_data() -> None:
    run = run_scan(
        "cfrp_plate",
        0,
        center=[-0.3, -0.1, 0.0],
        size=(0.06, 0.02),
        spacing=0.02,
        faults=Faults(force_spike=(3.0, 0.02, 250.0)),
    )
    r = run.result
    assert not r.completed and r.stop_reason == "over_force"
    assert "above the limit" in (r.stop_message or "")
    tel = r.recorder.telemetry()
    stage = tel["stage"]
    assert (stage == 3).any() and not r.reached.all()  # stopped mid-scan, data kept
    i_stop = int(np.flatnonzero(stage == 5)[0])
    assert tel["t"][i_stop] >= 3.0
    p_stop = tel["T_base_tcp"][i_stop, :3, 3]
    z = tel["T_base_tcp"][i_stop, :3, 2]
    p_end = tel["T_base_tcp"][-1, :3, 3]
    assert (p_stop - p_end) @ z > 0.045  # retracted ~50 mm along the normal
    assert not truth_contact(run)[-1]
    assert np.abs(tel["q"][-1] - tel["q"][-2]).max() < 1e-5  # at rest
