"""Scan benchmark: real-time factor of a full contact scan and the control-loop times.

Run: ``.venv/bin/python -m bench.scan``. A hull_section ROI raster (ground-truth plan,
20 mm lines, 30 mm/s, UT every 3 mm) runs in the quasi-static cell on one core. The
time of every component is measured in the same run (robot/contact step, lasers, UT
synthesis, controller), and the scan is repeated without the UT probe as the baseline,
so the table shows what the controller and each sensor cost relative to real time.
Writes bench/results/scan.json.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

RESULTS = Path(__file__).parent / "results"


class _Timed:
    """Wraps an object and accumulates the wall time of one method."""

    def __init__(self, inner: Any, method: str) -> None:
        self._inner = inner
        self._method = method
        self.total_s = 0.0
        self.calls = 0

    def __getattr__(self, name: str) -> Any:
        attr = getattr(self._inner, name)
        if name != self._method:
            return attr

        def timed(*a: Any, **k: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return attr(*a, **k)
            finally:
                self.total_s += time.perf_counter() - t0
                self.calls += 1

        return timed


def _scan(with_ut: bool, size: tuple[float, float]) -> dict[str, Any]:
    from backend.control import ContactScanner, plan_from_dict
    from sim.cell import build_cell, truth_raster_plan

    cell = build_cell("hull_section", 0)
    plan = plan_from_dict(
        truth_raster_plan(cell, center_part=[4.1, 2.0, -0.62], size_m=size, spacing_m=0.02)
    )
    cell.reset_robot(plan.approach[0])
    robot = _Timed(cell.robot, "sync")
    lasers = _Timed(cell.lasers, "read")
    probe = _Timed(cell.probe, "fire") if with_ut else None
    scanner = ContactScanner(robot, lasers, probe)  # type: ignore[arg-type]
    res = scanner.run(plan)
    tel = res.recorder.telemetry()
    sim_s = float(tel["t"][-1] - tel["t"][0])
    scan = tel["stage"] == 3
    comp = tel["loop_compute_s"][scan]
    return {
        "completed": res.completed,
        "waypoints": len(plan),
        "sim_time_s": sim_s,
        "wall_time_s": res.wall_time_s,
        "real_time_factor": sim_s / res.wall_time_s,
        "periods": len(tel["t"]),
        "robot_step_s_per_period": robot.total_s / max(robot.calls, 1),
        "lasers_s_per_period": lasers.total_s / max(lasers.calls, 1),
        "ut_s_per_shot": (probe.total_s / max(probe.calls, 1)) if probe else None,
        "ut_shots": probe.calls if probe else 0,
        "ut_share": (probe.total_s / res.wall_time_s) if probe else 0.0,
        "controller_compute_s": {
            "mean": float(comp.mean()),
            "p50": float(np.percentile(comp, 50)),
            "p90": float(np.percentile(comp, 90)),
            "p99": float(np.percentile(comp, 99)),
            "max": float(comp.max()),
        },
        "wall_s_per_period": res.wall_time_s / len(tel["t"]),
    }


def run(size: tuple[float, float] = (0.2, 0.08)) -> dict[str, Any]:
    """Full scan with UT and the no-UT baseline; returns the numbers."""
    full = _scan(True, size)
    base = _scan(False, size)
    return {
        "scene": "hull_section",
        "roi_m": list(size),
        "with_ut": full,
        "without_ut": base,
        "ut_slowdown_ratio": base["real_time_factor"] / full["real_time_factor"],
        "goal_real_time_factor": 10.0,
    }


def main() -> None:
    r = run()
    rows = [
        ("real-time factor, full scan with UT", r["with_ut"]["real_time_factor"], ">= 10"),
        ("real-time factor, no UT (baseline)", r["without_ut"]["real_time_factor"], ""),
        ("UT slowdown [ratio]", r["ut_slowdown_ratio"], ""),
        ("robot+contact step [ms/period]", 1e3 * r["with_ut"]["robot_step_s_per_period"], ""),
        ("lasers [ms/period]", 1e3 * r["with_ut"]["lasers_s_per_period"], ""),
        ("UT synthesis [ms/shot]", 1e3 * (r["with_ut"]["ut_s_per_shot"] or 0.0), ""),
        (
            "controller compute mean [ms]",
            1e3 * r["with_ut"]["controller_compute_s"]["mean"],
            "<< 2",
        ),
        ("controller compute p99 [ms]", 1e3 * r["with_ut"]["controller_compute_s"]["p99"], "< 2"),
        ("wall per 2 ms period [ms]", 1e3 * r["with_ut"]["wall_s_per_period"], "<= 0.2"),
    ]
    print(f"{'metric':<44}{'value':>12}  goal")
    for label, value, goal in rows:
        print(f"{label:<44}{value:>12.3f}  {goal}")
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "scan.json").write_text(json.dumps(r, indent=2, default=float))


if __name__ == "__main__":
    main()
