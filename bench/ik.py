"""Batched analytic IK vs a per-pose Python loop over the same poses.

Run: ``.venv/bin/python bench/ik.py`` (prints a table, writes bench/results/ik.json).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from backend.robot import fk, ik_flange

RESULTS = Path(__file__).parent / "results" / "ik.json"


def _best_of(fn: Any, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def run(n_batch: int = 100_000, n_loop: int = 2_000, seed: int = 0) -> dict[str, Any]:
    """Time IK on random reachable poses.

    Args:
        n_batch: Poses solved in one batched call.
        n_loop: Poses solved one call each (the baseline); the same first poses.
        seed: Seed of the random configurations.

    Returns:
        Rates [poses/s], their ratio and the worst FK residual of all returned solutions.
    """
    rng = np.random.default_rng(seed)
    T = fk(rng.uniform(-np.pi, np.pi, (n_batch, 6)))
    t_batch = _best_of(lambda: ik_flange(T), 3)
    t_loop = _best_of(lambda: [ik_flange(T[k]) for k in range(n_loop)], 1)
    res = ik_flange(T)
    Ts = np.repeat(T, 8, axis=0)[res.valid.reshape(-1)]
    err = float(np.abs(fk(res.q[res.valid]) - Ts).max())
    out: dict[str, Any] = {
        "n_batch": n_batch,
        "n_loop": n_loop,
        "batched_poses_per_s": n_batch / t_batch,
        "loop_poses_per_s": n_loop / t_loop,
        "max_fk_residual": err,
        "mean_solutions_per_pose": float(res.valid.sum(axis=1).mean()),
    }
    out["ratio"] = out["batched_poses_per_s"] / out["loop_poses_per_s"]
    try:
        import ur_analytic_ik

        Tc = [np.ascontiguousarray(t) for t in T[:n_loop]]
        t_cpp = _best_of(lambda: [ur_analytic_ik.ur10e.inverse_kinematics(t) for t in Tc], 1)
        out["ur_analytic_ik_loop_poses_per_s"] = n_loop / t_cpp
    except ImportError:
        pass
    return out


def main() -> None:
    out = run()
    rows = [
        ("batched ik_flange", out["batched_poses_per_s"]),
        ("per-pose ik_flange loop", out["loop_poses_per_s"]),
    ]
    if "ur_analytic_ik_loop_poses_per_s" in out:
        rows.append(("per-pose ur_analytic_ik (C++) loop", out["ur_analytic_ik_loop_poses_per_s"]))
    print(f"{'method':<38}{'poses/s':>14}")
    for name, rate in rows:
        print(f"{name:<38}{rate:>14,.0f}")
    print(
        f"batched / loop ratio: {out['ratio']:.0f}x; max FK residual {out['max_fk_residual']:.1e}"
    )
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
