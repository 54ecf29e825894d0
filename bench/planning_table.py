"""Issue 10's acceptance table: every built-in scene's stations with a near-whole-image
region, and the four rectangles of ``hull_section`` station 0, planned and judged
against the true scene.

``python -m bench.planning_table [--scenes a,b] [--points 1000] [--out FILE]``

Each row takes the station's default simulated capture (``sim.capture.capture_station``,
through the capture-format round trip), plans the region with ``make_plan``'s defaults,
and judges the plan document with ``sim.plan_eval.audit_plan``: coverage of the region's
reachable true surface (about ``--points`` samples, ``sim.plan_audit.region_truth``),
exact collisions of raster, transfers and approach at 0.01 rad, joint ranges, approach.
The near-whole-image region is the rectangle 5 % in from each image edge. Rows pass at
≥ 97 % coverage with an approach, no collision and no configuration out of range.
Prints the table; writes ``bench/results/planning_table.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

HULL_RECTANGLES = [(300, 150, 980, 570), (200, 100, 1080, 620), (100, 60, 1180, 660)]
"""The issue's three smaller rectangles on hull_section station 0 [px]."""
GOAL_COVERAGE = 0.97


def near_whole(width: int, height: int) -> tuple[int, int, int, int]:
    """The rectangle 5 % in from each edge: [63, 35]–[1215, 683] on a 1280 × 720 image."""
    return (
        round(0.05 * width) - 1,
        round(0.05 * height) - 1,
        round(0.95 * width) - 1,
        round(0.95 * height) - 1,
    )


def run_row(
    scene: str, station: int, rect: tuple[int, int, int, int] | None, points: int
) -> dict[str, Any]:
    """Capture, plan and judge one row."""
    from backend.core.errors import HullscanError
    from backend.perception import load_capture, parse_roi
    from backend.planning import make_plan
    from sim.capture import capture_station, write_capture
    from sim.plan_audit import region_truth
    from sim.plan_eval import audit_plan
    from sim.scene import load_scene
    from sim.truth import TruthChecker
    from sim.world import World

    t0 = time.perf_counter()
    world = World(load_scene(scene))
    cap = capture_station(world, station)
    H, W = cap.depth_m.shape
    r = rect if rect is not None else near_whole(W, H)
    u0, v0, u1, v1 = r
    roi = parse_roi({"polygons": [[[u0, v0], [u1, v0], [u1, v1], [u0, v1]]]})
    with tempfile.TemporaryDirectory() as tmp:
        write_capture(cap, tmp)
        bcap = load_capture(tmp)
    checker = TruthChecker(world, station, max_margin_m=0.05)
    truth = region_truth(world, station, cap, roi, checker=checker, target_points=points)
    t1 = time.perf_counter()
    row: dict[str, Any] = {
        "scene": scene,
        "station": station,
        "rect": list(r),
        "truth": truth.summary(),
    }
    try:
        t = time.perf_counter()
        doc = make_plan(bcap, roi).to_dict()
        row["plan_s"] = time.perf_counter() - t
    except HullscanError as exc:
        row.update(plan_error=f"{type(exc).__name__}: {exc.message}", passed=False)
        return row
    audit = audit_plan(doc, truth, checker, capture_q=cap.joint_positions).to_dict()
    meta = doc.get("meta", {})
    row.update(
        plan_error=None,
        n_waypoints=meta.get("n_waypoints"),
        n_raster_waypoints=meta.get("n_raster_waypoints"),
        planned_fraction=meta.get("planned_fraction"),
        n_transfers=len(doc.get("transfers") or []),
        approach_error=meta.get("approach_error"),
        rejection_breakdown=meta.get("rejection_breakdown"),
        audit=audit,
        truth_s=t1 - t0,
    )
    cov = audit.get("coverage")
    row["passed"] = bool(
        cov is not None
        and cov >= GOAL_COVERAGE
        and audit.get("approach_found")
        and sum(audit["collisions"].values()) == 0
        and audit["out_of_range"] == 0
    )
    return row


def rows_to_run(scenes: list[str]) -> list[tuple[str, int, tuple[int, int, int, int] | None]]:
    from sim.scene import load_scene

    out: list[tuple[str, int, tuple[int, int, int, int] | None]] = []
    for s in scenes:
        if s == "hull_section":
            out += [(s, 0, r) for r in HULL_RECTANGLES]
        out += [(s, k, None) for k in range(len(load_scene(s).stations))]
    return out


def line(row: dict[str, Any]) -> str:
    head = f"{row['scene']:<13} st{row['station']} {row['rect']!s:<22}"
    if row.get("plan_error"):
        return f"{head} FAIL  {row['plan_error']}"
    a = row["audit"]
    cov = a.get("coverage")
    return (
        f"{head} {'pass' if row['passed'] else 'FAIL'}  coverage "
        f"{'-' if cov is None else f'{100 * cov:5.1f} %'} of reachable "
        f"{100 * row['truth']['reachable_share']:5.1f} %, planned "
        f"{100 * (row['planned_fraction'] or 0):5.1f} %, "
        f"{row['n_waypoints']}/{row['n_raster_waypoints']} wp, {row['n_transfers']} transfers, "
        f"approach {'yes' if a.get('approach_found') else 'NO'}, "
        f"collisions {sum(a['collisions'].values())}, out of range {a['out_of_range']}, "
        f"plan {row['plan_s']:.1f} s"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--scenes",
        default="aerofoil,bowl,cfrp_plate,holed_plate,hull_section,sphere",
        help="comma-separated built-in scenes",
    )
    ap.add_argument("--points", type=int, default=1000, help="truth points per region")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "planning_table.json")
    args = ap.parse_args(argv)
    rows = []
    for scene, station, rect in rows_to_run(args.scenes.split(",")):
        row = run_row(scene, station, rect, args.points)
        rows.append(row)
        print(line(row), flush=True)
    n = sum(r["passed"] for r in rows)
    print(f"{n}/{len(rows)} rows pass (coverage >= {GOAL_COVERAGE:.0%}, approach, 0 collisions)")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"rows": rows}, indent=1, default=float))
    return 0 if n == len(rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
