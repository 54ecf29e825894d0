"""Capture benchmark: one simulated D415 frame (1280×720) of the hull section.

Run: ``.venv/bin/python -m bench.capture``. Prints a table and writes
bench/results/capture.json. The baseline in the same run is the bare Open3D ray cast of the
same 921 600 rays; the ratio shows what the sensor model (noise, dropouts, texture,
shading) costs on top of it. Goal: a capture (render only) in ≤ 0.5 s.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

RESULTS = Path(__file__).parent / "results"


def _best(fn: Any, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def run(repeats: int = 5) -> dict[str, Any]:
    """Time the render, the bare ray cast and a full station capture (IK + render + truth)."""
    from sim.camera import D415Spec, _pixel_rays, render_rgbd
    from sim.capture import capture_station
    from sim.scene import load_scene
    from sim.station_pose import default_target, reachable_camera_pose
    from sim.world import build_world

    t0 = time.perf_counter()
    world = build_world(load_scene("hull_section"))
    build_s = time.perf_counter() - t0
    from backend.robot import load_tool_calibration

    cal = load_tool_calibration("cw_probe")
    target, normal = default_target(world, 1)
    T_base_camera, _, _ = reachable_camera_pose(target, normal, 0.7, cal.T_flange_camera)
    T_cell_camera = world.T_cell_base[1] @ T_base_camera
    spec = D415Spec()
    rng = np.random.default_rng(0)
    d_cell = _pixel_rays(spec.width, spec.height, spec.fx) @ T_cell_camera[:3, :3].T
    origins = np.broadcast_to(T_cell_camera[:3, 3], d_cell.shape)
    render_rgbd(world, T_cell_camera, rng, spec)  # warm caches
    raycast_s = _best(lambda: world.cast(origins, d_cell), repeats)
    capture_s = _best(lambda: render_rgbd(world, T_cell_camera, rng, spec), repeats)
    station_s = _best(lambda: capture_station(world, 1), max(1, repeats // 2))
    return {
        "width": spec.width,
        "height": spec.height,
        "build_world_s": build_s,
        "raycast_s": raycast_s,
        "capture_s": capture_s,
        "capture_over_raycast": capture_s / raycast_s,
        "station_capture_s": station_s,
        "goal_capture_s": 0.5,
    }


def main() -> None:
    res = run()
    print(f"{'metric':<40}{'value':>10}  goal")
    print(f"{'build_world hull_section [s]':<40}{res['build_world_s']:>10.3f}")
    print(f"{'bare ray cast 1280x720 [s] (baseline)':<40}{res['raycast_s']:>10.3f}")
    print(f"{'capture 1280x720 [s]':<40}{res['capture_s']:>10.3f}  <= 0.5")
    print(f"{'capture / ray cast [ratio]':<40}{res['capture_over_raycast']:>10.2f}")
    print(f"{'capture_station (IK+render+truth) [s]':<40}{res['station_capture_s']:>10.3f}")
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "capture.json").write_text(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
