"""Randomised planning suite: generated cases, the planner, exact ground truth, the goals.

Run ``.venv/bin/python -m bench.planning_suite [--cases 200] [--seed 0] [--out FILE]``.
Case ``i`` of seed ``s`` is ``sim.scenegen.suite_case(s, i)`` (its generator is
``numpy.random.default_rng([s, i])``): a random part, paint, obstacles, station and
region, checked physically valid, with the region's true surface and what of it the
robot can reach. Each case is planned by ``backend.planning.plan.make_plan`` with its
default options from the capture (through the capture-format round trip) and the plan
document is judged by ``sim.plan_eval.audit_plan``. One line per case, then the summary
against the goals of issue 10; per-case rows and the summary go to
``bench/results/planning_suite.json``. Definitions: docs/planning-suite.md.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

GOALS = {
    "collisions": 0,
    "out_of_range": 0,
    "coverage_median": 0.97,
    "coverage_p5": 0.90,
    "approach_found_where_exists": 0.99,
}
"""Issue 10's goals for the suite."""


def run_case(
    seed: int, index: int, *, points: int = 1000, cache: Path | None = None
) -> dict[str, Any]:
    """Generate (or read from ``cache``), plan and judge case ``index`` of ``seed``; one
    JSON-ready row."""
    from backend.core.errors import HullscanError
    from backend.planning import make_plan
    from sim.case_store import load_case, save_case
    from sim.plan_eval import audit_plan
    from sim.scenegen import suite_case

    t0 = time.perf_counter()
    where = None if cache is None else cache / f"s{seed}_c{index}_p{points}"
    cached = where is not None and (where / "case.json").is_file()
    if cached:
        assert where is not None
        case = load_case(where)
    else:
        case = suite_case(seed, index, target_points=points)
        if where is not None:
            save_case(case, where)
    t1 = time.perf_counter()
    cap = case.backend_capture()
    row: dict[str, Any] = {
        "seed": seed,
        "index": index,
        "name": case.name,
        "cached": cached,
        "redraws": case.redraws,
        "rejected": list(case.rejected),
        "draw": _plain(case.draw),
        "truth": case.truth.summary(),
        "roi": case.roi.to_json(),
        "scene": case.scene.model_dump(mode="json", exclude_none=True),
    }
    try:
        doc = make_plan(cap, case.roi, seed=index).to_dict()
    except HullscanError as exc:
        row.update(plan_error=f"{type(exc).__name__}: {exc.message}")
        row["times_s"] = {"generate": t1 - t0, "plan": time.perf_counter() - t1, "audit": 0.0}
        return row
    t2 = time.perf_counter()
    audit = audit_plan(doc, case.truth, case.checker, capture_q=case.capture.joint_positions)
    t3 = time.perf_counter()
    meta = doc.get("meta", {})
    row.update(
        plan_error=None,
        plan={
            "version": doc.get("version"),
            "n_raster_waypoints": meta.get("n_raster_waypoints"),
            "n_waypoints": meta.get("n_waypoints"),
            "n_rejected": meta.get("n_rejected"),
            "rejection_breakdown": meta.get("rejection_breakdown")
            or dict(Counter(r["reason"] for r in doc.get("rejected", []))),
            "n_transfers": len(doc.get("transfers") or []),
            "approach_error": meta.get("approach_error"),
            "timings_ms": doc.get("timings_ms"),
        },
        audit=audit.to_dict(),
        times_s={"generate": t1 - t0, "plan": t2 - t1, "audit": t3 - t2},
    )
    return row


def _plain(d: dict[str, Any]) -> dict[str, Any]:
    return {k: (v.item() if isinstance(v, np.generic) else v) for k, v in d.items()}


def _pct(x: float | None) -> str:
    return "  -  " if x is None or np.isnan(x) else f"{100 * x:5.1f}%"


def case_line(row: dict[str, Any]) -> str:
    """One progress line of a case."""
    d, tr = row["draw"], row["truth"]
    head = (
        f"{row['name']:<14}{'*' if row.get('cached') else ' '}{d['kind']:<11} "
        f"obst {len(d['obstacles'])} "
        f"{d['roi_shape'][:4]}{'+h' if d['roi_holes'] else '  '} "
        f"pts {tr['n_points']:4d} reach {_pct(tr['reachable_share'])}"
    )
    t = row["times_s"]
    tail = f"gen {t['generate']:5.1f}s audit {t['audit']:5.1f}s"
    if row["plan_error"]:
        return f"{head}  PLAN FAILED ({row['plan_error'][:60]})  {tail}"
    a = row["audit"]
    c = a["collisions"]
    ap = ("found" if a["approach_found"] else "none ") + (
        "/exists" if a["approach_exists"] else "/-     "
    )
    first = " ".join(
        f"{k[0]}@{v['at']}:{1e3 * v.get('clearance_m', float('nan')):.1f}mm"
        + ("+self" if v["self"] else "")
        for k, v in a["first_collision"].items()
    )
    return (
        f"{head}  cov {_pct(a['coverage'])} coll r{c['raster']} t{c['transfer']} "
        f"a{c['approach']} oor {a['out_of_range']} appr {ap} "
        f"plan {a['plan_time_s']:5.2f}s {tail}" + (f"  first {first}" if first else "")
    )


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Suite figures against :data:`GOALS` (a failed plan covers 0)."""
    ok = [r for r in rows if not r["plan_error"]]
    cov = np.array(
        [0.0 if r["plan_error"] else (r["audit"]["coverage"] or 0.0) for r in rows], dtype=float
    )
    coll = {
        k: int(sum(r["audit"]["collisions"][k] for r in ok))
        for k in ("raster", "transfer", "approach")
    }
    motions = {
        k: int(sum(r["audit"]["n_motions"][k] for r in ok))
        for k in ("raster", "transfer", "approach")
    }
    exists = [r for r in ok if r["audit"]["approach_exists"]]
    found_e = sum(r["audit"]["approach_found"] for r in exists)
    plan_t = np.array([r["audit"]["plan_time_s"] for r in ok], dtype=float)
    inc = Counter[str]()
    for r in ok:
        inc.update(r["audit"]["inconsistent"])
    reasons = Counter(x.split(":")[0] for r in rows for x in r["rejected"])
    t = {k: float(np.mean([r["times_s"][k] for r in rows])) for k in ("generate", "plan", "audit")}
    fresh = [r["times_s"]["generate"] for r in rows if not r.get("cached")]
    s: dict[str, Any] = {
        "n_cases": len(rows),
        "n_plan_failed": len(rows) - len(ok),
        "kinds": dict(Counter(r["draw"]["kind"] for r in rows)),
        "collisions": coll,
        "n_motions": motions,
        "cases_with_collision": int(sum(sum(r["audit"]["collisions"].values()) > 0 for r in ok)),
        "out_of_range": int(sum(r["audit"]["out_of_range"] for r in ok)),
        "n_configurations": int(sum(r["audit"]["n_configurations"] for r in ok)),
        "coverage_median": float(np.median(cov)) if cov.size else float("nan"),
        "coverage_p5": float(np.percentile(cov, 5)) if cov.size else float("nan"),
        "coverage_min": float(cov.min()) if cov.size else float("nan"),
        "cases_below_0.90": int((cov < 0.90).sum()),
        "approach_exists": len(exists),
        "approach_found_where_exists": found_e / len(exists) if exists else float("nan"),
        "approach_found": int(sum(r["audit"]["approach_found"] for r in ok)),
        "approach_exactly_free": int(sum(r["audit"]["approach_free"] for r in ok)),
        "inconsistent": dict(inc),
        "plan_time_p50_s": float(np.percentile(plan_t, 50)) if plan_t.size else float("nan"),
        "plan_time_p95_s": float(np.percentile(plan_t, 95)) if plan_t.size else float("nan"),
        "redraws": int(sum(r["redraws"] for r in rows)),
        "redraw_reasons": dict(reasons),
        "mean_case_times_s": t,
        "n_cached": len(rows) - len(fresh),
        "mean_generate_fresh_s": float(np.mean(fresh)) if fresh else float("nan"),
    }
    s["goals_met"] = {
        "collisions": sum(coll.values()) == GOALS["collisions"] and len(ok) == len(rows),
        "out_of_range": s["out_of_range"] == GOALS["out_of_range"] and len(ok) == len(rows),
        "coverage_median": s["coverage_median"] >= GOALS["coverage_median"],
        "coverage_p5": s["coverage_p5"] >= GOALS["coverage_p5"],
        "approach_found_where_exists": not exists
        or s["approach_found_where_exists"] >= GOALS["approach_found_where_exists"],
    }
    return s


def summary_table(s: dict[str, Any], seed: int, indices: list[int]) -> str:
    """The summary as a text table against the goals."""

    def yes(k: str) -> str:
        return "met" if s["goals_met"][k] else "NOT met"

    c, m = s["collisions"], s["n_motions"]
    lines = [
        f"planning suite: {s['n_cases']} cases, seed {seed}, indices "
        f"{indices[0]}..{indices[-1]} (case i: numpy default_rng([{seed}, i]))",
        f"  kinds {s['kinds']}; plans failed {s['n_plan_failed']}; "
        f"redraws {s['redraws']} {s['redraw_reasons']}",
        f"  {'figure':<40} {'value':>22} {'goal':>10}",
        f"  {'colliding motions raster/transfer/appr.':<40} "
        f"{c['raster']}/{m['raster']} {c['transfer']}/{m['transfer']} "
        f"{c['approach']}/{m['approach']}".ljust(65)
        + f"{'0':>8}  {yes('collisions')}",
        f"  {'cases with a collision':<40} {s['cases_with_collision']:>22}",
        f"  {'configurations out of range':<40} "
        f"{s['out_of_range']:>10} of {s['n_configurations']:<9} {'0':>10}  {yes('out_of_range')}",
        f"  {'coverage median':<40} {_pct(s['coverage_median']):>22} {'97%':>10}  "
        f"{yes('coverage_median')}",
        f"  {'coverage p5 (min)':<40} "
        f"{_pct(s['coverage_p5']) + ' (' + _pct(s['coverage_min']).strip() + ')':>22} "
        f"{'90%':>10}  {yes('coverage_p5')}",
        f"  {'approach found where one exists':<40} "
        f"{_pct(s['approach_found_where_exists']) + ' of ' + str(s['approach_exists']):>22} "
        f"{'99%':>10}  {yes('approach_found_where_exists')}",
        f"  {'approach found / exactly free':<40} "
        f"{str(s['approach_found']) + ' / ' + str(s['approach_exactly_free']):>22}",
        f"  {'plan time p50 / p95':<40} "
        f"{s['plan_time_p50_s']:>9.2f} s / {s['plan_time_p95_s']:.2f} s",
        f"  {'inconsistent motions':<40} {s['inconsistent']}",
        "  mean time per case: "
        + ", ".join(f"{k} {v:.1f} s" for k, v in s["mean_case_times_s"].items())
        + f" ({s['n_cached']} cases read from the store; a fresh draw "
        f"{s['mean_generate_fresh_s']:.1f} s)",
    ]
    return "\n".join(lines)


def _git_commit() -> str:
    try:
        return subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=200, help="number of cases (default 200)")
    ap.add_argument("--seed", type=int, default=0, help="suite seed (default 0)")
    ap.add_argument("--start", type=int, default=0, help="first case index (default 0)")
    ap.add_argument(
        "--points", type=int, default=1000, help="truth points per region (default 1000)"
    )
    ap.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "planning_suite.json")
    ap.add_argument(
        "--cache",
        type=Path,
        default=ROOT / "bench" / "results" / "planning_suite_cases",
        help="store of generated cases, keyed by the generator's source fingerprint",
    )
    ap.add_argument("--no-cache", action="store_true", help="draw every case afresh")
    args = ap.parse_args(argv)
    from sim.case_store import fingerprint

    fp = fingerprint()
    cache = None if args.no_cache else args.cache / fp[:16]
    indices = list(range(args.start, args.start + args.cases))
    rows: list[dict[str, Any]] = []
    t0 = time.perf_counter()

    def report(row: dict[str, Any]) -> None:
        rows.append(row)
        el = time.perf_counter() - t0
        eta = el / len(rows) * (len(indices) - len(rows))
        print(
            f"[{len(rows):3d}/{len(indices)} {el / 60:5.1f} min, eta {eta / 60:5.1f} min] "
            + case_line(row),
            flush=True,
        )

    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as pool:
            futs = [
                pool.submit(run_case, args.seed, i, points=args.points, cache=cache)
                for i in indices
            ]
            for f in futs:
                report(f.result())
    else:
        for i in indices:
            report(run_case(args.seed, i, points=args.points, cache=cache))
    s = summarize(rows)
    print(summary_table(s, args.seed, indices))
    print(f"  wall {(time.perf_counter() - t0) / 60:.1f} min with {args.jobs} process(es)")
    out = {
        "seed": args.seed,
        "indices": indices,
        "case_rng": "numpy.random.default_rng([seed, index])",
        "points": args.points,
        "jobs": args.jobs,
        "wall_s": time.perf_counter() - t0,
        "commit": _git_commit(),
        "generator_fingerprint": fp,
        "cache": None if cache is None else str(cache),
        "machine": platform.platform(),
        "goals": GOALS,
        "summary": s,
        "rows": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1, default=float))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
