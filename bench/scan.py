"""Scan benchmark: real-time factor of a contact scan on the MuJoCo cell, and where time goes.

Run: ``.venv/bin/python -m bench.scan [--size W H]`` (default the full 1.0 × 0.5 m ROI; a
smaller one, e.g. ``--size 0.3 0.15``, runs in about a minute). hull_section station 0: a
simulated capture, an operator ROI of ``W × H`` m of surface, the real planner
(``backend.planning.make_plan``), then the closed-loop scan at 30 mm/s with the lasers,
UT (triggered every 3 mm, synthesised in batches at the end) and recording, on one core.

Measured in the same run:

* the **headline** real-time factor: the scan exactly as the ``scan`` job runs it (fresh
  cell, no timing wrappers, no ground-truth log), simulated time / wall (and CPU) time;
* the same scan again, instrumented: every component's wall time (robot step = MuJoCo
  physics + contact + F/T, lasers, UT trigger (film ray casts), UT synthesis, controller +
  recorder = the rest of the loop) and the distribution of the wall time of one whole
  control period; the run is deterministic, so its trajectory is checked identical;
* the **baseline**: the same joint trajectory replayed through ``SimRobot`` alone (fresh
  cell, joint velocity commands, no controller, lasers or UT), so
  ``scan_over_physics`` = scan wall time / physics-alone wall time shows what the
  controller side costs on top of the physics;
* the ground-truth acceptance numbers (``sim.scan_truth.truth_metrics``), and from the scan
  directory of the clean run (``write_scan_dir``: C-scans, friction, twin, summary) the
  probe-offset std and the twin's RMS distance to the true surface over the scanned region.

Writes bench/results/scan.json and the scan directory bench/results/scan_dir/.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

RESULTS = Path(__file__).parent / "results"


class _Timed:
    """Wraps an object and accumulates the wall time of some of its methods."""

    def __init__(self, inner: Any, *methods: str) -> None:
        self._inner = inner
        self._methods = set(methods)
        self.total_s: dict[str, float] = dict.fromkeys(methods, 0.0)
        self.calls: dict[str, int] = dict.fromkeys(methods, 0)
        self.stamps: list[float] = []

    def __getattr__(self, name: str) -> Any:
        attr = getattr(self._inner, name)
        if name not in self._methods:
            return attr

        def timed(*a: Any, **k: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return attr(*a, **k)
            finally:
                t1 = time.perf_counter()
                self.total_s[name] += t1 - t0
                self.calls[name] += 1
                if name == "sync":
                    self.stamps.append(t1)

        return timed


def _pct(x: Any) -> dict[str, float]:
    a = np.asarray(x, dtype=np.float64)
    return {
        "mean": float(a.mean()),
        "p50": float(np.percentile(a, 50)),
        "p90": float(np.percentile(a, 90)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
    }


def _physics_alone(q: Any, period: float) -> dict[str, float]:
    """Replay a joint trajectory (N, 6) through a fresh SimRobot; wall and CPU time."""
    from sim.cell import build_cell

    cell = build_cell("hull_section", 0)
    robot = cell.sim_robot
    robot.reset(q[0])
    qd = np.diff(q, axis=0) / period
    w0, c0 = time.perf_counter(), time.process_time()
    for v in qd:
        robot.command_joint_velocities(v)
        robot.sync()
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    err = float(np.abs(robot.state().q - q[-1]).max())
    return {"wall_s": wall, "cpu_s": cpu, "periods": len(qd), "final_q_error_rad": err}


def _scan_once(plan: Any, speed: float, *, instrumented: bool) -> dict[str, Any]:
    """One scan of ``plan`` on a fresh hull_section cell; the wrappers only when instrumented."""
    from backend.control import ContactScanner, ScanConfig, start_configuration
    from sim.cell import build_cell
    from sim.scan_truth import TruthLog

    # the robot stands where the capture was taken; the scan starts with the approach
    cell = build_cell("hull_section", 0, q0=start_configuration(plan))
    truth = TruthLog(cell) if instrumented else None
    robot: Any = _Timed(cell.robot, "sync") if instrumented else cell.robot
    lasers: Any = _Timed(cell.lasers, "read") if instrumented else cell.lasers
    probe: Any = _Timed(cell.probe, "trigger", "collect", "fire") if instrumented else cell.probe
    scanner = ContactScanner(robot, lasers, probe, config=ScanConfig(speed_m_s=speed))
    c0 = time.process_time()
    res = scanner.run(plan)
    cpu = time.process_time() - c0
    return {
        "cell": cell,
        "truth": truth,
        "robot": robot,
        "lasers": lasers,
        "probe": probe,
        "result": res,
        "cpu_s": cpu,
    }


def run(
    size: tuple[float, float] = (1.0, 0.5), speed: float = 0.03, scan_dir: Path | None = None
) -> dict[str, Any]:
    """Plan, scan (timed clean run + instrumented run), write the scan directory; the numbers."""
    from backend.control import plan_from_dict
    from backend.reconstruction import distance_to_mesh, write_scan_dir
    from bench.station_plan import plan_station_roi
    from sim.scan_truth import roi_true_surface, truth_metrics

    planned = plan_station_roi("hull_section", 0, size)
    plan = plan_from_dict(planned.plan)
    # The headline: the scan as the job runs it (no timing wrappers, no ground-truth log).
    clean = _scan_once(plan, speed, instrumented=False)
    res = clean["result"]
    tel = res.recorder.telemetry()
    sim_s = float(tel["t"][-1] - tel["t"][0])
    n = len(tel["t"])
    wall, cpu = res.wall_time_s, clean["cpu_s"]
    # The same scan again with every component timed and the ground truth logged.
    inst = _scan_once(plan, speed, instrumented=True)
    cell, truth = inst["cell"], inst["truth"]
    robot, lasers, probe = inst["robot"], inst["lasers"], inst["probe"]
    tel_i = inst["result"].recorder.telemetry()
    same = len(tel_i["t"]) == n and bool(np.array_equal(tel_i["q"], tel["q"]))
    wall_i = inst["result"].wall_time_s
    scan = tel["stage"] == 3
    sync_s = robot.total_s["sync"]
    laser_s = lasers.total_s["read"]
    trig_s = probe.total_s["trigger"]
    synth_s = probe.total_s["collect"]
    # The TruthLog callback runs inside sync: time its query alone (not appended to the log).
    t0 = time.perf_counter()
    for _ in range(200):
        cell.physics.contact_state(collisions=False)
    truth_s = (time.perf_counter() - t0) / 200 * n
    rest_s = wall_i - sync_s - laser_s - trig_s - synth_s
    period_wall = np.diff(np.asarray(robot.stamps))
    base = _physics_alone(tel["q"], cell.sim_robot.control_period_s)
    roi = roi_true_surface(cell, planned.capture, planned.roi_polygon_px)
    metrics = truth_metrics(cell, tel_i, truth, roi)
    shots = probe.calls["trigger"]
    # The scan directory of the clean run: C-scans, friction, twin, summary.
    t0 = time.perf_counter()
    out_dir = scan_dir or RESULTS / "scan_dir"
    outputs = write_scan_dir(res, out_dir)
    write_s = time.perf_counter() - t0
    twin_rms = float("nan")
    if outputs.twin is not None:
        scanned = outputs.twin.layers["scanned"] > 0.5
        d = distance_to_mesh(np.asarray(outputs.twin.mesh.vertices)[scanned], cell.mesh_base)
        twin_rms = float(np.sqrt(np.mean(d**2)))
    summary = outputs.summary
    return {
        "scene": "hull_section",
        "station": 0,
        "roi_m": list(size),
        "plan_waypoints": len(plan),
        "plan_time_s": planned.plan_time_s,
        "completed": res.completed,
        "stop_reason": res.stop_reason,
        "sim_time_s": sim_s,
        "wall_time_s": wall,
        "cpu_time_s": cpu,
        "real_time_factor": sim_s / wall,
        "real_time_factor_cpu": sim_s / cpu,
        "periods": n,
        "ut_shots": shots,
        "instrumented_run": {
            "identical_trajectory": same,
            "wall_time_s": wall_i,
            "real_time_factor": sim_s / wall_i,
        },
        "breakdown_s": {
            "robot_step (physics+contact+F/T)": sync_s - truth_s,
            "ground-truth log (test only)": truth_s,
            "lasers": laser_s,
            "ut_trigger (film ray casts)": trig_s,
            "ut_synthesis (batched)": synth_s,
            "controller+recorder (rest)": rest_s,
        },
        "per_period_ms": {
            "robot_step": 1e3 * (sync_s - truth_s) / n,
            "lasers": 1e3 * laser_s / n,
            "ut (trigger + synthesis)": 1e3 * (trig_s + synth_s) / n,
            "controller+recorder": 1e3 * rest_s / n,
        },
        "ut_ms_per_shot": {
            "trigger": 1e3 * trig_s / max(shots, 1),
            "synthesis": 1e3 * synth_s / max(shots, 1),
        },
        "control_period_wall_ms": {k: 1e3 * v for k, v in _pct(period_wall).items()},
        "controller_compute_ms_scan": {
            k: 1e3 * v for k, v in _pct(tel["loop_compute_s"][scan]).items()
        },
        "baseline_physics_alone": {
            **base,
            "real_time_factor": base["periods"] * cell.sim_robot.control_period_s / base["wall_s"],
        },
        "scan_over_physics": wall / base["wall_s"] * base["periods"] / max(n - 1, 1),
        "truth": {
            **metrics,
            "twin_rms_mm": twin_rms * 1e3,
            "probe_offset_std_mm": summary.get("probe_offset_std_mm"),
            "coverage_fraction": summary.get("coverage_fraction"),
        },
        "scan_dir": str(out_dir),
        "scan_dir_write_s": write_s,
        "load_average_1min": os.getloadavg()[0],
        "goal_real_time_factor": 10.0,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", nargs=2, type=float, default=(1.0, 0.5), metavar=("W", "H"))
    ap.add_argument("--out", type=Path, default=RESULTS / "scan.json")
    ap.add_argument("--scan-dir", type=Path, default=RESULTS / "scan_dir")
    a = ap.parse_args()
    r = run((a.size[0], a.size[1]), scan_dir=a.scan_dir)
    b = r["baseline_physics_alone"]
    rows = [
        ("real-time factor, full scan (wall)", r["real_time_factor"], ">= 10"),
        ("real-time factor, full scan (CPU)", r["real_time_factor_cpu"], ""),
        (
            "real-time factor, instrumented rerun (wall)",
            r["instrumented_run"]["real_time_factor"],
            "",
        ),
        ("real-time factor, physics alone (baseline)", b["real_time_factor"], ""),
        ("scan wall / physics-alone wall [ratio]", r["scan_over_physics"], ""),
        ("robot step [ms/period]", r["per_period_ms"]["robot_step"], ""),
        ("lasers [ms/period]", r["per_period_ms"]["lasers"], ""),
        ("UT trigger + synthesis [ms/period]", r["per_period_ms"]["ut (trigger + synthesis)"], ""),
        ("controller+recorder [ms/period]", r["per_period_ms"]["controller+recorder"], ""),
        ("UT trigger [ms/shot]", r["ut_ms_per_shot"]["trigger"], ""),
        ("UT synthesis [ms/shot]", r["ut_ms_per_shot"]["synthesis"], ""),
        ("control period wall p50 [ms]", r["control_period_wall_ms"]["p50"], "<= 0.2"),
        ("control period wall p99 [ms]", r["control_period_wall_ms"]["p99"], ""),
        ("controller compute p99 [ms]", r["controller_compute_ms_scan"]["p99"], "< 2"),
    ]
    print(f"{r['plan_waypoints']} waypoints, {r['sim_time_s']:.1f} s simulated, ROI {r['roi_m']}")
    print(f"{'metric':<46}{'value':>10}  goal")
    for label, value, goal in rows:
        print(f"{label:<46}{value:>10.3f}  {goal}")
    print(json.dumps(r["truth"], indent=1))
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(r, indent=2, default=float))


if __name__ == "__main__":
    main()
