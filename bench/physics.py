"""Physics real-time factor with the probe in contact under 500 Hz control.

Run: ``.venv/bin/python -m bench.physics``. Presses the CW probe onto the CFRP plate and the
hull side with a PI force loop (50 N) and slides it at 30 mm/s for a few simulated seconds.
The real-time factor is simulated time / wall time of the control loop (goal ≥ 10). The
baseline in the same run is the bare MuJoCo stepping of the same model (no contact
bookkeeping, no controller): the ratio shows the cost of the Python side. CPU time is
reported beside wall time because this machine's two cores are shared.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

RESULTS = Path(__file__).parent / "results"


def _one(scene: str, sim_s: float) -> dict[str, Any]:
    from sim.physics import SimRobot, build_physics
    from sim.physics.press import configuration_for, press_and_slide, surface_frame, tool_pose_over

    t0 = time.perf_counter()
    cell = build_physics(scene, 0)
    build_s = time.perf_counter() - t0
    p, n = surface_frame(cell.mesh_base, cell.heightfield.T_base_patch[:3, 3])
    robot = SimRobot(cell, q0=configuration_for(tool_pose_over(p, n, 0.01), cell))
    press_and_slide(robot, duration_s=1.0)  # touch and settle (not timed)
    w0, c0 = time.perf_counter(), time.process_time()
    log = press_and_slide(robot, duration_s=sim_s, slide_m_s=0.03)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    settled = log.t_s >= log.t_s[0] + 0.5  # after the slide's start-up transient
    F = -log.wrench_tcp[settled, 2]
    m, d = cell.model, cell.data
    steps = round(sim_s / cell.timestep_s)
    w1 = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(m, d)
    bare = time.perf_counter() - w1
    return {
        "scene": scene,
        "build_s": build_s,
        "sim_s": sim_s,
        "wall_s": wall,
        "cpu_s": cpu,
        "real_time_factor": sim_s / wall,
        "real_time_factor_cpu": sim_s / cpu,
        "bare_mujoco_real_time_factor": sim_s / bare,
        "force_mean_n": float(F.mean()),
        "force_std_n": float(F.std()),
        "force_max_dev_n": float(np.abs(F - 50.0).max()),
        "mu_measured": float(-log.wrench_tcp[settled, 0].mean() / F.mean()),
    }


def run(sim_s: float = 3.0) -> dict[str, Any]:
    """Benchmark both scenes; ``real_time_factor`` is the slower (worst) scene's."""
    rows = [_one(s, sim_s) for s in ("cfrp_plate", "hull_section")]
    for r in rows:
        print(
            f"{r['scene']:<14} RTF wall {r['real_time_factor']:6.2f}  cpu "
            f"{r['real_time_factor_cpu']:6.2f}  bare MuJoCo {r['bare_mujoco_real_time_factor']:7.1f}"
            f"  F {r['force_mean_n']:.2f}±{r['force_std_n']:.3f} N  μ {r['mu_measured']:.3f}"
        )
    return {
        "real_time_factor": min(r["real_time_factor"] for r in rows),
        "real_time_factor_cpu": min(r["real_time_factor_cpu"] for r in rows),
        "load_average_1min": os.getloadavg()[0],
        "scenes": rows,
    }


def main() -> None:
    out = run()
    print(
        f"real-time factor (worst scene): {out['real_time_factor']:.2f} wall, "
        f"{out['real_time_factor_cpu']:.2f} cpu  [goal >= 10]; load {out['load_average_1min']:.1f}"
    )
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "physics.json").write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
