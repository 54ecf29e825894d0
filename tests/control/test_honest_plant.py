"""The scan acceptance on the honest plant (``sim.plant.HONEST``), hull_section station 0.

The run of ``test_scan_acceptance.py`` on a shorter region (an ROI of 0.1 × 0.05 m of
surface instead of 0.3 × 0.15 m, to stay under a minute), planned from a capture with the
plant's camera errors and scanned at 30 mm/s with UR10e F/T noise and drift, RTDE-like
latency and timestamp jitter, encoder noise and calibrated-residual laser / tcp mount
errors. Tolerances sit just above the measured figures (docs/physics.md, "The honest
plant"; ``python -m bench.honest_plant --size 0.1 0.05``).
"""

from __future__ import annotations

import pytest

from bench.honest_plant import measure
from sim.plant import HONEST

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def figures() -> dict[str, float]:
    m = measure("honest", (0.1, 0.05), seed=0)
    print("hull_section on the honest plant (0.1 x 0.05 m ROI):", m)
    return m


def test_honest_plant_is_on(figures: dict[str, float]) -> None:
    """The controller sees the plant's jitter and the F/T its datasheet noise."""
    assert 190.0 <= figures["loop_std_us"] <= 212.0  # σ 200 µs
    assert 1 <= figures["latency_periods"] <= 3
    assert HONEST.ft_sigma_force_n <= figures["force_ft_std_n"] <= 1.85  # 1.73 measured


def test_honest_contact_force_and_normality(figures: dict[str, float]) -> None:
    m = figures
    assert m["completed"] == 1.0 and m["reached_fraction"] == 1.0
    assert m["contact_held_fraction"] >= 0.995  # 1.0 measured
    assert abs(m["force_true_mean_n"] - 50.0) <= 0.3  # 50.10
    assert m["force_true_std_n"] <= 0.55  # 0.454
    assert abs(m["force_ft_mean_n"] - 50.0) <= 0.3  # 50.00
    assert m["normal_error_true_deg_p95"] <= 0.35  # 0.261


def test_honest_coverage_offset_and_twin(figures: dict[str, float]) -> None:
    m = figures
    assert m["roi_covered_fraction"] >= 0.99  # 1.0
    assert 0.0 < m["probe_offset_std_mm"] <= 0.025  # 0.0206
    assert m["twin_rms_mm"] <= 0.19  # 0.149 (ideal plant: 0.027)
