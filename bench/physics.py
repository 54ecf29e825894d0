"""Physics real-time factor with the probe in contact under 500 Hz control.

Run: ``.venv/bin/python -m bench.physics``. Presses the CW probe onto the CFRP plate and the
hull side with a PI force loop (50 N) and slides it at 30 mm/s; the timed part is
``sim_s`` simulated seconds of sliding contact, repeated ``repeats`` times (consecutive
stretches of the same slide; force and μ are reported over the first). The real-time factor (RTF) is simulated time / time of the control loop
(goal ≥ 10), by wall clock and by process CPU time (this machine's two cores are shared, so
wall time includes waiting for a core).

Baseline in the same run: **MuJoCo alone** on the same model, replaying the same joint
trajectory from the same state (per control period: set the arm, move the tile window,
``mj_step(model, data, nstep)``) with no contact read-back, friction, Jacobian solve, state
or controller. ``overhead`` = loop time / MuJoCo-alone time (1.0 would be free Python).
Each figure is the best of the repeats, measured interleaved with its baseline.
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


def _mujoco_alone(cell: Any, d0: mujoco.MjData, q_start: Any, q: Any, period: float) -> tuple:
    """Replay joint trajectory ``q`` (T, 6) from state ``d0`` with MuJoCo only; (wall, cpu)."""
    m = cell.model
    d = mujoco.MjData(m)
    mujoco.mj_copyData(d, m, d0)
    nstep = round(period / m.opt.timestep)
    q_prev = np.vstack([q_start[None], q[:-1]])
    qd = (q - q_prev) / period
    qi, vi = cell._qpos_ix, cell._dof_ix
    fid = cell.face_geom_id
    tiles = cell.tiles
    w0, c0 = time.perf_counter(), time.process_time()
    for k in range(len(q)):
        if tiles is not None:
            tiles.follow(d, d.geom_xpos[fid])
        d.qpos[qi] = q_prev[k]
        d.qvel[vi] = qd[k]
        mujoco.mj_step(m, d, nstep)
    return time.perf_counter() - w0, time.process_time() - c0


#: Contact-model variants benchmarked: the default, and 8 mm tiles in a 7 × 7 window (faster;
#: tile sag ≤ ~50 µm instead of ~20-30 µm, fewer face proxies loaded on a curved part).
VARIANTS: dict[str, dict[str, Any]] = {
    "default": {},
    "tiles_8mm": {"tile_window": 7, "tile_stride": 2},
}


def _one(scene: str, sim_s: float, repeats: int, variant: str = "default") -> dict[str, Any]:
    from sim.physics import ContactParams, SimRobot, build_physics
    from sim.physics.press import configuration_for, press_and_slide, surface_frame, tool_pose_over

    t0 = time.perf_counter()
    cell = build_physics(scene, 0, params=ContactParams(**VARIANTS[variant]))
    build_s = time.perf_counter() - t0
    assert cell.heightfield is not None  # both scenes' parts are non-convex
    p, n = surface_frame(cell.mesh_base, cell.heightfield.T_base_patch[:3, 3])
    robot = SimRobot(cell, q0=configuration_for(tool_pose_over(p, n, 0.01), cell))
    press_and_slide(robot, duration_s=1.0)  # touch and settle (not timed)
    press_and_slide(robot, duration_s=0.5, slide_m_s=0.03)  # slide start-up (not timed)
    loop_w, loop_c, bare_w, bare_c, F, Ft = [], [], [], [], [], []
    for _ in range(repeats):
        d0 = mujoco.MjData(cell.model)
        mujoco.mj_copyData(d0, cell.model, cell.data)
        q_start = robot.state().q
        w0, c0 = time.perf_counter(), time.process_time()
        log = press_and_slide(robot, duration_s=sim_s, slide_m_s=0.03)
        loop_w.append(time.perf_counter() - w0)
        loop_c.append(time.process_time() - c0)
        bw, bc = _mujoco_alone(cell, d0, q_start, log.q, robot.control_period_s)
        bare_w.append(bw)
        bare_c.append(bc)
        F.append(-log.wrench_tcp[:, 2])
        Ft.append(-log.wrench_tcp[:, 0])
    Fn, Fx = F[0], Ft[0]  # force and μ over the first stretch (the hull curves away later)
    lw, lc, bw_, bc_ = min(loop_w), min(loop_c), min(bare_w), min(bare_c)
    return {
        "scene": scene,
        "variant": variant,
        "build_s": build_s,
        "sim_s": sim_s,
        "repeats": repeats,
        "physics_step_s": cell.timestep_s,
        "ncon_last": int(cell.data.ncon),
        "wall_s": lw,
        "cpu_s": lc,
        "real_time_factor": sim_s / lw,
        "real_time_factor_cpu": sim_s / lc,
        "mujoco_alone_real_time_factor": sim_s / bw_,
        "mujoco_alone_real_time_factor_cpu": sim_s / bc_,
        "overhead_wall": lw / bw_,
        "overhead_cpu": lc / bc_,
        "us_per_period_cpu": lc / round(sim_s / robot.control_period_s) * 1e6,
        "force_mean_n": float(Fn.mean()),
        "force_std_n": float(Fn.std()),
        "force_max_dev_n": float(np.abs(Fn - 50.0).max()),
        "mu_measured": float(Fx.mean() / Fn.mean()),
    }


def run(sim_s: float = 2.0, repeats: int = 3) -> dict[str, Any]:
    """Benchmark both scenes; ``real_time_factor`` is the worst scene's with the default model."""
    rows = [_one(s, sim_s, repeats, v) for v in VARIANTS for s in ("cfrp_plate", "hull_section")]
    for r in rows:
        print(
            f"{r['scene']:<13} {r['variant']:<9} RTF wall {r['real_time_factor']:5.1f}  cpu "
            f"{r['real_time_factor_cpu']:5.1f} | MuJoCo alone wall "
            f"{r['mujoco_alone_real_time_factor']:5.1f}  cpu "
            f"{r['mujoco_alone_real_time_factor_cpu']:5.1f} | loop/MuJoCo cpu "
            f"{r['overhead_cpu']:.2f}  ({r['us_per_period_cpu']:.0f} us/period)"
            f"  F {r['force_mean_n']:.2f}±{r['force_std_n']:.3f} N  μ {r['mu_measured']:.3f}"
        )
    default = [r for r in rows if r["variant"] == "default"]
    return {
        "real_time_factor": min(r["real_time_factor"] for r in default),
        "real_time_factor_cpu": min(r["real_time_factor_cpu"] for r in default),
        "mujoco_alone_real_time_factor_cpu": min(
            r["mujoco_alone_real_time_factor_cpu"] for r in default
        ),
        "variants": {
            v: min(r["real_time_factor_cpu"] for r in rows if r["variant"] == v) for v in VARIANTS
        },
        "load_average_1min": os.getloadavg()[0],
        "cpu_count": os.cpu_count(),
        "scenes": rows,
    }


def main() -> None:
    out = run()
    print(
        f"real-time factor (worst scene): {out['real_time_factor']:.1f} wall, "
        f"{out['real_time_factor_cpu']:.1f} cpu  [goal >= 10]; MuJoCo alone "
        f"{out['mujoco_alone_real_time_factor_cpu']:.1f} cpu; load {out['load_average_1min']:.1f}"
    )
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "physics.json").write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
