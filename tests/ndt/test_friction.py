"""Friction coefficient and per-line normalisation."""

from __future__ import annotations

import numpy as np
import pytest

from backend.ndt import NdtError
from backend.ndt.friction import friction_coefficient, line_statistics, relative_to_line


def test_mu_is_tangential_over_normal() -> None:
    w = np.zeros((3, 6))
    w[0, :3] = [3.0, 4.0, -50.0]  # |Ft| = 5 N at 50 N
    w[1, :3] = [0.0, -10.0, -40.0]
    w[2, :3] = [1.0, 0.0, -2.0]  # below the contact threshold
    mu = friction_coefficient(w)
    assert mu[0] == pytest.approx(0.1) and mu[1] == pytest.approx(0.25)
    assert np.isnan(mu[2])
    with pytest.raises(NdtError, match=r"\(N, 6\)"):
        friction_coefficient(np.zeros((3, 3)))


def test_relative_to_line() -> None:
    mu = np.array([0.2, 0.2, 0.4, 0.5, 0.5, np.nan])
    line = np.array([0, 0, 0, 1, 1, 1])
    rel = relative_to_line(mu, line)
    assert np.allclose(rel[:5], [1.0, 1.0, 2.0, 1.0, 1.0]) and np.isnan(rel[5])
    st = line_statistics(mu, line)
    assert st[1]["count"] == 2 and st[0]["median"] == pytest.approx(0.2)


def test_friction_map_from_a_scan_sees_a_rough_patch() -> None:
    """A friction map μ(p) in the simulated cell shows up where it is (ground truth)."""
    from backend.control import ContactScanner, plan_from_dict
    from sim.cell import build_cell
    from sim.truth_plan import truth_raster_plan

    probe = build_cell("cfrp_plate", 0)
    T_pb = np.linalg.inv(probe.T_base_part)

    def mu_map(p_base: np.ndarray) -> np.ndarray:
        y = (p_base @ T_pb[:3, :3].T + T_pb[:3, 3])[:, 1]
        return np.where(y > -0.1, 0.4, 0.2)

    cell = build_cell("cfrp_plate", 0, friction=mu_map)
    doc = truth_raster_plan(cell, center_part=[-0.3, -0.1, 0.0], size_m=(0.08, 0.0), spacing_m=0.02)
    plan = plan_from_dict(doc)
    cell.reset_robot(plan.approach[0])
    res = ContactScanner(cell.robot, cell.lasers, None).run(plan)
    tel = res.recorder.telemetry()
    m = (tel["stage"] == 3) & tel["contact"]
    mu = friction_coefficient(tel["wrench"][m])
    y = cell.to_part(tel["T_base_tcp"][m, :3, 3])[:, 1]
    assert np.nanmedian(mu[y > -0.09]) == pytest.approx(0.4, abs=0.03)
    assert np.nanmedian(mu[y < -0.11]) == pytest.approx(0.2, abs=0.03)
