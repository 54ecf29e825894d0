"""The UR10e adapter against the simulator's own robot: a whole hull_section ROI scanned both ways.

Run: ``.venv/bin/python -m bench.ur_adapter [--size W H] [--latency N] [--gain G]``
(default the full 1.0 × 0.5 m ROI, one period of command latency, the configured
orientation gain). hull_section station 0: a simulated capture, the operator ROI, the real
planner, then the same closed-loop scan twice on fresh cells: through the simulator's
``SimRobot`` directly, and through ``backend.hardware.URRobot`` over the fake ur_rtde
interfaces (``sim.fake_rtde``, the same ``SimRobot`` as the plant, commands acting
``--latency`` periods late). Prints the ground-truth figures of both
(``sim.scan_truth.truth_metrics``) with their ratio; writes bench/results/ur_adapter.json.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).parent / "results"
FIGURES = (
    "contact_held_fraction",
    "force_true_mean_n",
    "force_true_std_n",
    "force_ft_std_n",
    "normal_error_true_deg_p95",
    "roi_covered_fraction",
)


def _scan(planned: Any, *, adapter: bool, latency: int, gain: float | None) -> dict[str, Any]:
    """One scan of the planned ROI on a fresh cell; its ground-truth figures."""
    from backend.control import ContactScanner, ScanConfig, plan_from_dict, start_configuration
    from sim.cell import build_cell
    from sim.fake_rtde import ur_rtde_cell
    from sim.scan_truth import TruthLog, roi_true_surface, truth_metrics

    plan = plan_from_dict(planned.plan)
    cell = build_cell("hull_section", 0, q0=start_configuration(plan))
    if adapter:
        cell = ur_rtde_cell(cell, latency_periods=latency)
    truth = TruthLog(cell)
    cfg = ScanConfig(speed_m_s=0.03)
    if gain is not None:
        cfg = replace(cfg, orientation_gain=gain)
    res = ContactScanner(cell.robot, cell.lasers, cell.probe, config=cfg).run(plan)
    roi = roi_true_surface(cell, planned.capture, planned.roi_polygon_px)
    m = truth_metrics(cell, res.recorder.telemetry(), truth, roi)
    return {
        "completed": res.completed,
        "stop_reason": res.stop_reason,
        "wall_time_s": res.wall_time_s,
        "periods": len(res.recorder),
        **{k: float(m[k]) for k in FIGURES},
    }


def run(
    size: tuple[float, float] = (1.0, 0.5), *, latency: int = 1, gain: float | None = None
) -> dict[str, Any]:
    """Plan the ROI once, scan it through both robots; the figures."""
    from backend.control import ScanConfig
    from bench.station_plan import plan_station_roi

    planned = plan_station_roi("hull_section", 0, size)
    sim = _scan(planned, adapter=False, latency=latency, gain=gain)
    ur = _scan(planned, adapter=True, latency=latency, gain=gain)
    return {
        "scene": "hull_section",
        "station": 0,
        "roi_m": list(size),
        "latency_periods": latency,
        "orientation_gain": ScanConfig().orientation_gain if gain is None else gain,
        "simulator_robot": sim,
        "ur_adapter": ur,
        "ratio": {k: ur[k] / sim[k] if sim[k] else float("nan") for k in FIGURES},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=float, nargs=2, default=(1.0, 0.5), metavar=("W", "H"))
    ap.add_argument("--latency", type=int, default=1, help="command latency [periods]")
    ap.add_argument("--gain", type=float, default=None, help="orientation gain (default: config)")
    ap.add_argument("--out", type=Path, default=RESULTS / "ur_adapter.json")
    a = ap.parse_args()
    r = run((a.size[0], a.size[1]), latency=a.latency, gain=a.gain)
    print(
        f"hull_section station 0, ROI {a.size[0]} x {a.size[1]} m, latency {r['latency_periods']} "
        f"period(s), orientation gain {r['orientation_gain']}"
    )
    print(f"{'figure':<28}{'SimRobot':>12}{'URRobot+fake':>14}{'ratio':>8}")
    for k in ("completed", "stop_reason", "periods", "wall_time_s", *FIGURES):
        s, u = r["simulator_robot"][k], r["ur_adapter"][k]
        ratio = f"{r['ratio'][k]:8.3f}" if k in FIGURES else ""
        fmt = (lambda v: f"{v:.4g}") if isinstance(s, float) else str
        print(f"{k:<28}{fmt(s):>12}{fmt(u):>14}{ratio}")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(r, indent=2))
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
