"""The scan acceptance figures on the ideal and the honest plant, side by side.

The run of ``tests/control/test_scan_acceptance.py``: hull_section station 0, a simulated
capture, an operator ROI of about 0.3 × 0.15 m of surface planned by the real planner
(``backend.planning.make_plan``) and scanned at 30 mm/s on the MuJoCo cell, once with
``build_cell(plant="ideal")`` and once with ``plant="honest"`` (:mod:`sim.plant`). On the
honest plant the capture, too, carries the plant's camera errors (depth-scale bias, mount
offset), so the plan is made from what a real D415 would have seen.

Run: ``python -m bench.honest_plant [--size W H] [--seed N] [--json PATH]``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from typing import Any

import numpy as np

from backend.control import ContactScanner, ScanConfig, plan_from_dict, start_configuration
from backend.perception import Roi, load_capture, rectangle
from backend.planning import make_plan
from backend.reconstruction import distance_to_mesh, write_scan_dir
from sim.capture import Capture, capture_station, write_capture
from sim.cell import build_cell
from sim.plant import PlantModel, resolve_plant
from sim.scan_truth import TruthLog, roi_true_surface, truth_metrics

SCENE, STATION = "hull_section", 0
FIGURES = (
    ("completed", "scan completed [1/0]"),
    ("reached_fraction", "waypoints reached [-]"),
    ("contact_held_fraction", "contact held [-]"),
    ("force_true_mean_n", "true force mean [N]"),
    ("force_true_std_n", "true force std [N]"),
    ("force_ft_mean_n", "F/T force mean [N]"),
    ("force_ft_std_n", "F/T force std [N]"),
    ("normal_error_true_deg_p95", "normal error p95 [deg]"),
    ("roi_covered_fraction", "ROI coverage [-]"),
    ("probe_offset_std_mm", "probe-offset std [mm]"),
    ("twin_rms_mm", "twin RMS [mm]"),
    ("loop_std_us", "loop σ_t seen by the controller [µs]"),
    ("latency_periods", "command latency [periods]"),
)


def plan_roi(
    plant: PlantModel, size_m: tuple[float, float], *, seed: int = 0
) -> tuple[dict[str, Any], Capture, Any]:
    """Capture the station with the plant's camera errors and plan an ROI of ``size_m``
    around the image centre (as ``bench.station_plan.plan_station_roi`` does)."""
    sim_cap = capture_station(
        SCENE, STATION, distance=1.0, seed=seed, errors=plant.capture_errors()
    )
    with tempfile.TemporaryDirectory() as tmp:
        write_capture(sim_cap, tmp)
        cap = load_capture(tmp)
    z = float(np.median(cap.depth_m[cap.depth_m > 0]))
    f = float(cap.intrinsics.K[0, 0])
    w, h = size_m[0] * f / z, size_m[1] * f / z
    cu, cv = cap.intrinsics.width / 2, cap.intrinsics.height / 2
    poly = rectangle(cu - w / 2, cv - h / 2, cu + w / 2, cv + h / 2)
    plan = make_plan(cap, Roi((poly,)), seed=seed)
    return plan.to_dict(), sim_cap, poly


def measure(
    plant: PlantModel | str, size_m: tuple[float, float] = (0.3, 0.15), *, seed: int = 0
) -> dict[str, float]:
    """The acceptance figures of one plant (keys of :data:`FIGURES`, plus timing)."""
    pm = resolve_plant(plant)
    t0 = time.perf_counter()
    doc, capture, poly = plan_roi(pm, size_m, seed=seed)
    plan = plan_from_dict(doc)
    cell = build_cell(SCENE, STATION, q0=start_configuration(plan), seed=seed, plant=pm)
    truth = TruthLog(cell)
    scanner = ContactScanner(
        cell.robot, cell.lasers, cell.probe, config=ScanConfig(speed_m_s=0.03, ut_spacing_m=0.003)
    )
    result = scanner.run(plan)
    with tempfile.TemporaryDirectory() as tmp:
        out = write_scan_dir(result, tmp)
    roi = roi_true_surface(cell, capture, poly)
    m = truth_metrics(cell, result.recorder.telemetry(), truth, roi)
    figures = {k: float(m[k]) for k, _ in FIGURES if k in m}
    figures["probe_offset_std_mm"] = float(out.summary["probe_offset_std_mm"])
    twin = out.twin
    if twin is not None:
        scanned = twin.layers["scanned"] > 0.5
        d = distance_to_mesh(np.asarray(twin.mesh.vertices)[scanned], cell.mesh_base)
        figures["twin_rms_mm"] = float(np.sqrt(np.mean(d**2)) * 1e3)
    figures["loop_std_us"] = scanner.timer.std_s * 1e6
    figures["completed"] = float(result.completed and bool(result.reached.all()))
    figures["reached_fraction"] = float(result.reached.mean())
    if not result.completed:
        print(f"{plant}: stopped: {result.stop_reason} ({result.stop_message})")
    figures["latency_periods"] = float(cell.sim_robot.latency_periods)
    figures["wall_s"] = time.perf_counter() - t0
    return figures


def table(rows: dict[str, dict[str, float]]) -> str:
    """A Markdown table of the figures, one column per plant."""
    names = list(rows)
    lines = ["| figure | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]
    for key, label in FIGURES:
        vals = [rows[n].get(key, float("nan")) for n in names]
        lines.append(f"| {label} | " + " | ".join(f"{v:.4g}" for v in vals) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=float, nargs=2, default=(0.3, 0.15), metavar=("W", "H"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--plants", nargs="+", default=["ideal", "honest"])
    ap.add_argument("--json", default=None, help="also write the figures to this file")
    a = ap.parse_args(argv)
    size = (float(a.size[0]), float(a.size[1]))
    rows = {p: measure(p, size, seed=a.seed) for p in a.plants}
    print(f"{SCENE} station {STATION}, ROI {size[0]} x {size[1]} m of surface, seed {a.seed}")
    print(table(rows))
    for p, r in rows.items():
        print(f"{p}: {r['wall_s']:.0f} s wall")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=2)


if __name__ == "__main__":
    main()
