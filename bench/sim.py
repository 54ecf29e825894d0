"""Simulated-cell benchmark: capture time, physics real-time factor, batched IK throughput.

Run: ``.venv/bin/python -m bench.sim``. Prints a table and writes bench/results/sim.json.
Each section compares against a baseline in the same run where one exists (goal in brackets).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).parent / "results"


def main() -> None:
    from bench import capture, ik, physics

    sections: dict[str, dict[str, Any]] = {}
    for name, mod in (("capture", capture), ("physics", physics), ("ik", ik)):
        print(f"== {name}")
        sections[name] = mod.run()
    print()
    print(f"{'metric':<56}{'value':>14}  goal")
    cap, phys, ik_ = sections["capture"], sections["physics"], sections["ik"]
    rows = [
        ("capture 1280x720 [s]", cap.get("capture_s"), "<= 0.5"),
        ("capture / bare ray cast, same run [ratio]", cap.get("capture_over_raycast"), ""),
        ("physics real-time factor, probe in contact", phys.get("real_time_factor"), ">= 10"),
        (
            "MuJoCo alone, same model [real-time factor]",
            phys.get("mujoco_alone_real_time_factor_cpu"),
            "",
        ),
        ("batched IK [poses/s]", ik_.get("batched_poses_per_s"), ">= 1000000"),
        (
            "batched IK / previous implementation, same run [ratio]",
            ik_.get("ratio_to_reference"),
            "",
        ),
        ("batched IK / per-pose loop, same run [ratio]", ik_.get("ratio"), ""),
    ]
    for label, value, goal in rows:
        text = "n/a" if value is None else f"{value:,.3f}" if value < 100 else f"{value:,.0f}"
        print(f"{label:<56}{text:>14}  {goal}")
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "sim.json").write_text(json.dumps(sections, indent=2, default=float))


if __name__ == "__main__":
    main()
