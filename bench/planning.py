"""Planning benchmark: collision pre-check throughput vs an exact FCL loop, plan time.

Run ``.venv/bin/python bench/planning.py``; prints a table and writes
``bench/results/planning.json``. Uses the simulated ``hull_section`` station 0 when the
simulator is importable, else the synthetic hull of the tests.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from backend.core.transforms import invert_T, so3_exp  # noqa: E402
from backend.perception import (  # noqa: E402
    Capture,
    Roi,
    cloud_from_capture,
    rectangle,
)
from backend.planning import (  # noqa: E402
    CollisionChecker,
    FclRobot,
    FreeSpace,
    fcl_mesh,
    make_plan,
    raster_path,
)
from backend.robot import ik_flange  # noqa: E402


def _capture() -> tuple[Capture, str]:
    try:
        import tempfile

        from backend.perception import load_capture
        from sim.capture import capture_station, write_capture

        cap = capture_station("hull_section", 0, distance=1.0)  # collision-free pose
        d = Path(tempfile.mkdtemp())
        write_capture(cap, d)
        return load_capture(d), "hull_section station 0"
    except ImportError:
        from tests.perception.synthetic import HullScene, robot_capture

        return robot_capture(HullScene())[0], "synthetic hull"


def _cloud_mesh(cap: Capture, stride: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Triangulate the depth image on a pixel grid (the cloud as an FCL mesh)."""
    cloud = cloud_from_capture(cap)
    idx = cloud.index[::stride, ::stride]
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
    tris = np.concatenate(
        [np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)]
    )
    tris = tris[np.all(tris >= 0, axis=1)]
    P = cloud.points
    edge = np.max(np.linalg.norm(P[tris] - P[np.roll(tris, 1, axis=1)], axis=2), axis=1)
    return P, tris[edge < 0.05]


def run(n_configs: int = 20000, n_fcl: int = 300, seed: int = 0) -> dict[str, Any]:
    """Measure checker throughput vs an exact per-configuration FCL loop, and plan time."""
    rng = np.random.default_rng(seed)
    cap, source = _capture()
    Z = float(np.median(cap.depth_m[cap.depth_m > 0]))
    f = cap.intrinsics.K[0, 0]
    w, h = 1.0 * f / Z, 0.5 * f / Z
    roi = Roi((rectangle(640 - w / 2, 360 - h / 2, 640 + w / 2, 360 + h / 2),))
    cloud = cloud_from_capture(cap)
    t0 = time.perf_counter()
    checker = CollisionChecker(cloud.points, free_space=FreeSpace.from_cloud(cloud))
    build_s = time.perf_counter() - t0
    cloud_only = CollisionChecker(cloud.points)
    r = raster_path(
        cloud, roi.mask(cap.intrinsics.width, cap.intrinsics.height), spacing_m=0.05, step_m=0.05
    )
    qs = []
    while sum(len(q) for q in qs) < n_configs:
        k = rng.integers(0, len(r), 512)
        T = r.T_base_tcp[k].copy()
        T[:, :3, :3] = T[:, :3, :3] @ so3_exp(rng.normal(0, 0.35, (k.size, 3)))
        T[:, :3, 3] -= rng.uniform(-0.1, 0.25, k.size)[:, None] * T[:, :3, 2]
        ik = ik_flange(T @ invert_T(checker.tool.T_flange_tcp))
        qs.append(ik.q[ik.valid])
    q = np.concatenate(qs)[:n_configs]
    checker.check(q[:2000])  # warm-up (first-touch of the field, k-d tree pages)
    t0, c0 = time.perf_counter(), time.process_time()
    res = checker.check(q)
    dt, dt_cpu = time.perf_counter() - t0, time.process_time() - c0
    cloud_only.check(q[:2000])
    t0 = time.perf_counter()
    res_cloud = cloud_only.check(q)
    dt_cloud = time.perf_counter() - t0
    t0 = time.perf_counter()
    res_tool = checker.check(q, tool_env=False)  # arm + self only (tool once per waypoint)
    dt_arm = time.perf_counter() - t0
    V, F = _cloud_mesh(cap)
    env = [fcl_mesh(V, F)]
    robot = FclRobot(checker.tool)
    t0, c0 = time.perf_counter(), time.process_time()
    for qi in q[:n_fcl]:
        robot.set_configuration(qi)
        robot.collides(env, margin_m=checker.margin_m)
    dt_fcl, dt_fcl_cpu = time.perf_counter() - t0, time.process_time() - c0
    make_plan(cap, roi)  # warm-up: imports, tool calibration
    t0, c0 = time.perf_counter(), time.process_time()
    plan = make_plan(cap, roi)
    plan_s, plan_cpu = time.perf_counter() - t0, time.process_time() - c0
    out = {
        "source": source,
        "n_configs": len(q),
        "collision_fraction": float(res.collides.mean()),
        "checker_configs_per_s": len(q) / dt,
        "checker_configs_per_cpu_s": len(q) / dt_cpu,
        "checker_arm_only_configs_per_s": len(q) / dt_arm,
        "cloud_only_configs_per_s": len(q) / dt_cloud,
        "cloud_only_collision_fraction": float(res_cloud.collides.mean()),
        "arm_only_collision_fraction": float(res_tool.collides.mean()),
        "fcl_loop_configs_per_s": n_fcl / dt_fcl,
        "fcl_loop_configs_per_cpu_s": n_fcl / dt_fcl_cpu,
        "speedup": (len(q) / dt) / (n_fcl / dt_fcl),
        "speedup_cpu": (len(q) / dt_cpu) / (n_fcl / dt_fcl_cpu),
        "checker_build_s": build_s,
        "fcl_env_triangles": int(F.shape[0]),
        "plan_total_s": plan_s,
        "plan_cpu_s": plan_cpu,
        "plan_rejected": int(plan.meta["n_rejected"]),
        "plan_approach": plan.approach is not None,
        "plan_timings_ms": plan.timings_ms,
        "plan_waypoints": int(plan.meta["n_waypoints"]),
        "plan_lines": int(plan.meta["n_lines"]),
        "goal_configs_per_s": 100_000,
        "goal_plan_s": 2.0,
    }
    return out


def main() -> None:
    res = run()
    rows = [
        ("checker [configs/s wall]", f"{res['checker_configs_per_s']:,.0f}"),
        ("checker [configs/s CPU]", f"{res['checker_configs_per_cpu_s']:,.0f}"),
        ("arm+self only [cfg/s]", f"{res['checker_arm_only_configs_per_s']:,.0f}"),
        ("no carving [cfg/s]", f"{res['cloud_only_configs_per_s']:,.0f}"),
        (
            "colliding carve / not",
            f"{res['collision_fraction']:.3f} / {res['cloud_only_collision_fraction']:.3f}",
        ),
        ("FCL loop [configs/s]", f"{res['fcl_loop_configs_per_s']:,.1f}"),
        ("speed-up (wall / CPU)", f"{res['speedup']:.0f}x / {res['speedup_cpu']:.0f}x"),
        ("plan total [s wall]", f"{res['plan_total_s']:.2f}"),
        ("plan total [s CPU]", f"{res['plan_cpu_s']:.2f}"),
        ("approach / rejected", f"{res['plan_approach']} / {res['plan_rejected']}"),
        ("waypoints / lines", f"{res['plan_waypoints']} / {res['plan_lines']}"),
    ]
    print(f"planning benchmark on {res['source']}")
    for k, v in rows:
        print(f"  {k:<24} {v:>14}")
    print("  stages [ms]:", res["plan_timings_ms"])
    out = ROOT / "bench" / "results" / "planning.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
