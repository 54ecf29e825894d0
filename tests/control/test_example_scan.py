"""The scan example runs end to end and its ground-truth checks hold."""

from __future__ import annotations

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_scan_example_plans_scans_and_checks_against_ground_truth(tmp_path: Path) -> None:
    spec = importlib.util.spec_from_file_location(
        "scan_roi", ROOT / "examples" / "03_scan" / "01_scan_roi.py"
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    report = mod.main(["--size", "0.1", "0.05", "--out", str(tmp_path / "scan")])
    for name in ("summary.json", "telemetry.npz", "twin.glb", "friction.png"):
        assert (tmp_path / "scan" / name).is_file(), name
    truth = report["ground_truth"]
    assert truth["contact_held_fraction"] >= 0.98
    assert truth["roi_covered_fraction"] >= 0.97
    assert abs(truth["force_true_mean_n"] - 50.0) < 1.0
    assert truth["normal_error_true_deg_p95"] < 3.0
    assert 0.0 < truth["twin_rms_mm"] < 0.5
    assert 0.0 < report["measured"]["probe_offset_std_mm"] < 0.5
