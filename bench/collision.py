"""The planner's collision checker on configurations near the part: false positives and
missed collisions against exact ground truth, throughput, and an exact coal baseline.

``.venv/bin/python -m bench.collision [--quick] [--out FILE]``

For every built-in scene station (``--quick``: three of them) and suite cases
``sim.scenegen.suite_case(0, i)`` for i < 10 (``--quick``: 2) the station's simulated
capture goes through the capture-format round trip, and the planner's checker is built
from it exactly as ``make_plan`` builds it (``backend.planning.plan_checker``: cloud,
unseen-space policy, known-free path, margin 1 cm). Configurations near the part are
drawn the way the planner meets them:

- **contact**: every in-range IK branch of the tool pose on true surface points of the
  region (z = −normal, 4 yaws about it, ``sim.plan_audit.contact_poses``), tcp as the
  contact-patch centre (the region is the near-whole-image rectangle on built-in
  scenes, the case's drawn region on suite cases);
- **lifted**: the same poses 2–10 cm up the normal, every in-range IK branch, no patch;
- **perturbed**: lifted configurations with each joint moved by U(−0.3, 0.3) rad, those
  within the joint ranges, no patch.

Ground truth is ``sim.truth.TruthChecker`` (coal on the same capsules and boxes against
the part's triangles, the obstacles and the floor). A **false positive** is a
configuration the planner calls colliding while the truth, at the planner's margins
(``margin_m`` to the scene, ``self_margin_m`` between bodies) and with the same contact
patch (tool bodies ignore the part within ``patch_radius_m`` of the tcp), calls it free;
its cause is *self* (the planner's hit is a self-collision), *policy* (the planner built
with ``carve=False``, the cloud alone, calls it free: the unseen-space policy made it
collide) or *cloud* (the seen cloud itself, the contact patch's rules included). For a
sample of them the JSON gives the true clearance of the whole configuration
(``TruthChecker.env_clearance``, the smallest over the bodies: on contact
configurations usually the tool's, about 1.7 cm from the part at the patch's edge). A
**missed** collision is a configuration the planner calls free while the truth finds
contact at zero margin (scene or self).

Throughput is configurations per second of ``CollisionChecker.check`` on 10 000
contact configurations (with patch centres) and on 10 000 free-space ones (lifted and
perturbed), best of three after a warm-up. The baseline, in the same run, is coal on the
cloud the checker holds (the points within its reach), one collision object per body,
each body against the environment with ``security_margin`` = the margin, bodies in
order from the tool to the shoulder, stopping at the first hit: (1) the cloud as a
``coal.OcTree`` at the checker's exact-stage voxel (3 mm: exact on the voxelised cloud,
up to 2.6 mm more conservative than the points), (2) the cloud as an OBBRSS BVH of one
degenerate triangle per point (exact on the points). It runs on 500 free
configurations against the checker built with ``carve=False`` and ``self_check=False``
(the cloud only, as the baseline sees it); the table gives both rates, the ratio and the
agreement. Prints one row per station and a summary; writes
``bench/results/collision.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from backend.planning import CollisionChecker  # noqa: E402
from backend.robot import UR10E  # noqa: E402
from bench.collision_baselines import baseline, throughput  # noqa: E402
from bench.collision_stations import (  # noqa: E402
    BUILTIN,
    FULL,
    GOAL_FP,
    GOAL_RATE,
    KINDS,
    QUICK,
    QUICK_BUILTIN,
    TOOL,
    Configs,
    Sizes,
    Station,
    builtin_station,
    concat,
    near_part_configs,
    planner_checkers,
    resample,
    subsample,
    suite_station,
)


# -- accuracy ---------------------------------------------------------------------------
def accuracy(
    st: Station, checker: CollisionChecker, cloud_only: CollisionChecker, c: Configs, n_clear: int
) -> dict[str, Any]:
    """False positives and missed collisions of the planner's checker on one kind."""
    n = len(c)
    out: dict[str, Any] = {"n": n}
    if n == 0:
        return out | {"fp": 0, "missed": 0, "collides": 0}
    res = checker.check(c.q, patch_centers=c.patch)
    res0 = cloud_only.check(c.q, patch_centers=c.patch)
    col = res.collides
    truth = st.truth
    rho = checker.patch_radius_m
    fp = np.zeros(n, dtype=bool)
    i = np.nonzero(col)[0]
    if i.size:
        sub = c.take(i)
        hit = truth.collides(
            sub.q,
            margin_m=checker.margin_m,
            patch_centers=sub.patch,
            patch_radius_m=rho,
            self_margin_m=checker.self_margin_m,
        )
        fp[i] = ~hit
    missed = np.zeros(n, dtype=bool)
    j = np.nonzero(~col)[0]
    if j.size:
        sub = c.take(j)
        missed[j] = truth.collides(
            sub.q, margin_m=0.0, patch_centers=sub.patch, patch_radius_m=rho, self_margin_m=0.0
        )
    self_fp = fp & res.self_collision
    policy_fp = fp & ~res.self_collision & ~res0.collides
    cloud_fp = fp & ~res.self_collision & res0.collides
    names = checker.body_names
    bodies = Counter(names[b] for b in res.body[fp & ~res.self_collision])
    out.update(
        collides=int(col.sum()),
        collides_cloud_only=int(res0.collides.sum()),
        fp=int(fp.sum()),
        fp_policy=int(policy_fp.sum()),
        fp_cloud=int(cloud_fp.sum()),
        fp_self=int(self_fp.sum()),
        fp_bodies=dict(bodies.most_common(6)),
        missed=int(missed.sum()),
    )
    # how far the false positives really are from the scene (env ones, a sample)
    k = np.nonzero(fp & ~res.self_collision)[0]
    if k.size:
        k = k[:n_clear]
        sub = c.take(k)
        d = truth.env_clearance(sub.q, patch_centers=sub.patch, patch_radius_m=rho)
        cause = np.where(policy_fp[k], "policy", "cloud")
        out["fp_clearance_m"] = {
            cz: [round(float(x), 4) for x in np.percentile(d[cause == cz], [0, 50, 100])]
            for cz in ("policy", "cloud")
            if np.any(cause == cz)
        }
    if missed.any():
        m = np.nonzero(missed)[0][:20]
        out["missed_examples"] = [
            {
                "q": [round(float(x), 6) for x in c.q[t]],
                "patch": None if c.patch is None else [round(float(x), 6) for x in c.patch[t]],
            }
            for t in m
        ]
    return out


# -- one station ------------------------------------------------------------------------
def run_station(st: Station, sizes: Sizes, seed: int) -> dict[str, Any]:
    """Accuracy, throughput and baseline of one station."""
    from backend.robot import load_tool_calibration

    t0 = time.perf_counter()
    tool = load_tool_calibration(TOOL)
    robot = UR10E
    rng = np.random.default_rng(seed)
    checker, cloud_only = planner_checkers(st, tool, robot)
    ref = st.capture.T_base_camera[:3, 0]
    pools = near_part_configs(
        st.points, st.normals, ref, tool, robot, rng, max(sizes.batch, sizes.perturbed)
    )
    want = {"contact": sizes.contact, "lifted": sizes.lifted, "perturbed": sizes.perturbed}
    sample = {k: subsample(pools[k], want[k], rng) for k in KINDS}
    row: dict[str, Any] = {
        "station": st.name,
        "n_points": int(st.points.shape[0]),
        "pool": {k: len(pools[k]) for k in KINDS},
        "cloud_points": int(checker.points.shape[0]),
    }
    acc = {k: accuracy(st, checker, cloud_only, sample[k], sizes.clearance) for k in KINDS}
    t1 = time.perf_counter()
    free_pool = concat([pools["lifted"], pools["perturbed"]])
    rate: dict[str, float] = {}
    if len(pools["contact"]) and len(free_pool):
        rate = throughput(
            checker,
            resample(pools["contact"], sizes.batch, rng),
            resample(free_pool, sizes.batch, rng),
        )
    t2 = time.perf_counter()
    free_sample = concat([sample["lifted"], sample["perturbed"]])
    base = baseline(cloud_only, subsample(free_sample, sizes.baseline, rng), 0.003)
    n = sum(a["n"] for a in acc.values())
    fp = sum(a["fp"] for a in acc.values())
    row.update(
        accuracy=acc,
        n=n,
        fp=fp,
        fp_share=fp / n if n else 0.0,
        missed=sum(a["missed"] for a in acc.values()),
        throughput=rate,
        baseline=base,
        seconds={
            "accuracy": round(t1 - t0, 2),
            "throughput": round(t2 - t1, 2),
            "baseline": round(time.perf_counter() - t2, 2),
        },
    )
    return row


# -- report -----------------------------------------------------------------------------
def sources() -> dict[str, str]:
    """The git commit and SHA-256 (16 hex) of the checker's sources as measured (the
    working tree may differ from the commit)."""
    import hashlib
    import subprocess

    out: dict[str, str] = {}
    try:
        out["git_head"] = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        out["git_head"] = "unknown"
    for f in sorted((ROOT / "backend" / "planning").glob("*.py")):
        out[str(f.relative_to(ROOT))] = hashlib.sha256(f.read_bytes()).hexdigest()[:16]
    return out


def _pct(a: int, n: int) -> str:
    return f"{100.0 * a / n:5.2f}" if n else "    -"


HEADER = (
    f"{'station':<18} {'n':>5} {'coll%':>5} {'FP%':>5} {'FPc%':>5} {'FPf%':>5} "
    f"{'pol/cld/self':>12} {'miss':>4} {'cont/s':>7} {'free/s':>7} {'env/s':>7} "
    f"{'oct/s':>6} {'bvh/s':>5} {'x oct':>6} {'agree o/b':>11}"
)


def line(row: dict[str, Any]) -> str:
    a = row["accuracy"]
    n = row["n"]
    nc = a["contact"]["n"]
    fpc = a["contact"]["fp"]
    nf = a["lifted"]["n"] + a["perturbed"]["n"]
    fpf = a["lifted"]["fp"] + a["perturbed"]["fp"]
    col = sum(x.get("collides", 0) for x in a.values())
    causes = "/".join(
        str(sum(x.get(f"fp_{c}", 0) for x in a.values())) for c in ("policy", "cloud", "self")
    )
    r = row["throughput"]
    b = row["baseline"]

    def k(x: float | None) -> str:
        return "-" if x is None else f"{x / 1e3:.1f}k"

    agree = (
        f"{100 * b['octree']['agree']:.1f}/{100 * b['bvh']['agree']:.1f}" if "octree" in b else "-"
    )
    return (
        f"{row['station']:<18} {n:>5} {_pct(col, n)} {_pct(row['fp'], n)} {_pct(fpc, nc)} "
        f"{_pct(fpf, nf)} {causes:>12} {row['missed']:>4} {k(r.get('contact')):>7} "
        f"{k(r.get('free')):>7} {k(b.get('planner_env_rate')):>7} "
        f"{k(b.get('octree', {}).get('rate')):>6} {b.get('bvh', {}).get('rate', 0):>5.0f} "
        f"{b.get('ratio_octree', float('nan')):>6.2f} {agree:>11}"
    )


def summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    n = sum(r["n"] for r in rows)
    fp = sum(r["fp"] for r in rows)
    missed = sum(r["missed"] for r in rows)
    worst = max(rows, key=lambda r: r["fp_share"])
    rc = [r["throughput"]["contact"] for r in rows if "contact" in r["throughput"]]
    rf = [r["throughput"]["free"] for r in rows if "free" in r["throughput"]]
    bo = [r["baseline"]["octree"]["rate"] for r in rows if "octree" in r["baseline"]]
    bb = [r["baseline"]["bvh"]["rate"] for r in rows if "bvh" in r["baseline"]]
    pe = [r["baseline"]["planner_env_rate"] for r in rows if "octree" in r["baseline"]]
    causes = {
        c: sum(x.get(f"fp_{c}", 0) for r in rows for x in r["accuracy"].values())
        for c in ("policy", "cloud", "self")
    }
    by_kind = {
        k: {
            "n": sum(r["accuracy"][k]["n"] for r in rows),
            "fp": sum(r["accuracy"][k]["fp"] for r in rows),
            "missed": sum(r["accuracy"][k]["missed"] for r in rows),
        }
        for k in KINDS
    }
    med = lambda v: float(np.median(v)) if v else None  # noqa: E731
    octs = [r["baseline"]["octree"] for r in rows if "octree" in r["baseline"]]
    return {
        "stations": len(rows),
        "n": n,
        "fp": fp,
        "fp_share": fp / n if n else 0.0,
        "fp_causes": causes,
        "by_kind": by_kind,
        "worst_station": worst["station"],
        "worst_fp_share": worst["fp_share"],
        "stations_over_fp_goal": [r["station"] for r in rows if r["fp_share"] > GOAL_FP],
        "missed": missed,
        "rate_contact_median": med(rc),
        "rate_contact_min": min(rc) if rc else None,
        "rate_free_median": med(rf),
        "rate_free_min": min(rf) if rf else None,
        "baseline_octree_median": med(bo),
        "baseline_bvh_median": med(bb),
        "planner_env_median": med(pe),
        "ratio_octree_median": med([p / o for p, o in zip(pe, bo, strict=True)]),
        "ratio_bvh_median": med([p / o for p, o in zip(pe, bb, strict=True)]),
        "baseline_octree_calls_median": med([o["calls_per_config"] for o in octs]),
        "baseline_python_share_median": med([o["python_share"] for o in octs]),
        "baseline_octree_no_python_median": med([o["rate_without_python"] for o in octs]),
        "goals": {
            "missed == 0": missed == 0,
            f"FP <= {GOAL_FP:.0%} (pooled)": fp / n <= GOAL_FP if n else False,
            f"FP <= {GOAL_FP:.0%} (every station)": worst["fp_share"] <= GOAL_FP,
            f"rate >= {GOAL_RATE:.0f}/s (contact, every station)": bool(rc)
            and min(rc) >= GOAL_RATE,
            f"rate >= {GOAL_RATE:.0f}/s (free, every station)": bool(rf) and min(rf) >= GOAL_RATE,
        },
    }


def print_summary(s: dict[str, Any]) -> None:
    def k(x: float | None) -> str:
        return "-" if x is None else f"{x / 1e3:.1f}k/s"

    print(
        f"\n{s['stations']} stations, {s['n']} configurations near the part: "
        f"false positives {s['fp']} ({100 * s['fp_share']:.2f} %; policy {s['fp_causes']['policy']}, "
        f"cloud {s['fp_causes']['cloud']}, self {s['fp_causes']['self']}), worst "
        f"{s['worst_station']} {100 * s['worst_fp_share']:.2f} %; missed {s['missed']}"
    )
    for kind, v in s["by_kind"].items():
        print(f"  {kind:<9} n {v['n']:>6}  FP {_pct(v['fp'], v['n'])} %  missed {v['missed']}")
    print(
        f"throughput (best of 3, batches of 10k): contact median {k(s['rate_contact_median'])} "
        f"(min {k(s['rate_contact_min'])}), free median {k(s['rate_free_median'])} "
        f"(min {k(s['rate_free_min'])})"
    )
    print(
        f"baseline (free configs, cloud only, env only): planner {k(s['planner_env_median'])}, "
        f"coal octree {k(s['baseline_octree_median'])} (planner x{s['ratio_octree_median']:.2f}), "
        f"coal point BVH {k(s['baseline_bvh_median'])} (planner x{s['ratio_bvh_median']:.1f})"
    )
    if s.get("baseline_python_share_median") is not None:
        print(
            f"  coal octree: {s['baseline_octree_calls_median']:.1f} body tests per "
            f"configuration, Python's share of its time about "
            f"{100 * s['baseline_python_share_median']:.0f} % (without it "
            f"{k(s['baseline_octree_no_python_median'])})"
        )
    for g, ok in s["goals"].items():
        print(f"  [{'pass' if ok else 'FAIL'}] {g}")


def stations_to_run(quick: bool) -> list[tuple[str, int]]:
    """(scene, station) of the built-in rows; suite rows are ("", index)."""
    builtin = (
        list(QUICK_BUILTIN) if quick else [(s, k) for s, n in BUILTIN.items() for k in range(n)]
    )
    sizes = QUICK if quick else FULL
    return builtin + [("", i) for i in range(sizes.suite_cases)]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description="False positives and missed collisions of the planner's collision "
        "checker near the part against exact ground truth, its throughput, and a coal "
        "baseline (see the module docstring)."
    )
    ap.add_argument("--quick", action="store_true", help="3 built-in stations, 2 suite cases")
    ap.add_argument("--seed", type=int, default=0, help="seed of the configuration draws")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "collision.json")
    args = ap.parse_args(argv)
    sizes = QUICK if args.quick else FULL
    src = sources()
    rows: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    print(HEADER)
    for scene, k in stations_to_run(args.quick):
        t = time.perf_counter()
        st = builtin_station(scene, k, sizes.points) if scene else suite_station(k)
        setup = time.perf_counter() - t
        row = run_station(st, sizes, args.seed)
        row["seconds"]["setup"] = round(setup, 2)
        rows.append(row)
        print(line(row), flush=True)
    s = summary(rows)
    print_summary(s)
    changed = sorted(k for k, v in sources().items() if src.get(k) != v)
    if changed:
        print(f"note: these sources changed while the benchmark ran: {', '.join(changed)}")
    src["changed_during_run"] = ",".join(changed)
    print(f"({time.perf_counter() - t0:.0f} s)")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps(
            {
                "sizes": sizes.__dict__,
                "seed": args.seed,
                "sources": src,
                "summary": s,
                "rows": rows,
            },
            indent=1,
            default=float,
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
