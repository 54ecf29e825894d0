"""Stitching hull_section's stations against exact ground truth, and error growth along a side.

``.venv/bin/python -m bench.hull [--trials N] [--seed S] [--out FILE]``

1. **hull_section, 3 stations** (realistic calibration errors: 0.5 % depth-scale bias per
   capture, the camera mount 1 mm / 0.2° off its nominal calibration): per trial each
   station's work-area capture and face-on code shots at 0.5 m (M2 and M4 between
   neighbours, M3 from all three), stitched with each method (``plane``, ``thesis``,
   ``pnp``). Per link and per station: position error [mm] at a work point 0.8 m in front
   of the base and rotation error [mrad]; the SSIM of every homography; wall time per
   stage.
2. **A 15-station side** (17 m, stations 1.1 m apart): the frame graph alone, with link
   errors drawn from the measured ``plane`` links of part 1 (each link's error is one of
   those measured, in a random direction) and from thesis-grade links (2.5 mm / 5 mrad): a
   chain, and a chain with skip links (a code seen from three stations); spanning tree and
   pose graph. Worst-station error at the work point, median and p95.

The plans, scans and the hull twin of the whole-hull workflow are not part of it yet.
Prints a table and writes ``bench/results/hull.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CODE = "hullscan:hull_section:{}"
CODE_SIZE_M = 0.12121212
CODE_SHOTS = {0: ("M2", "M3"), 1: ("M2", "M3", "M4"), 2: ("M3", "M4")}
WORK_POINT = np.array([0.8, 0.0, 0.0, 1.0])


def _errors(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    d = (T_est - T_true) @ WORK_POINT
    R = T_est[:3, :3].T @ T_true[:3, :3]
    return float(np.linalg.norm(d)), float(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))


def _pct(v: list[float], scale: float = 1e3) -> dict[str, float]:
    a = np.asarray(v, dtype=np.float64) * scale
    return {k: round(float(np.percentile(a, q)), 2) for k, q in (("p50", 50), ("p95", 95))} | {
        "max": round(float(a.max()), 2)
    }


def hull_section(trials: int, seed: int) -> dict[str, Any]:
    """Part 1: captures → links → frame graph on hull_section."""
    from backend.core.transforms import invert_T
    from backend.stitching import StationCapture, stitch_captures
    from sim.capture import REALISTIC, capture_marker, capture_station
    from sim.scene import load_scene
    from sim.world import build_world

    world = build_world(load_scene("hull_section"))
    methods = ("plane", "thesis", "pnp")
    links: dict[str, list[tuple[float, float]]] = {m: [] for m in methods}
    at_code: dict[str, list[float]] = {m: [] for m in methods}
    stations: dict[str, list[tuple[float, float]]] = {m: [] for m in methods}
    ssim: list[float] = []
    t_capture, t_stitch = 0.0, {m: 0.0 for m in methods}
    for trial in range(trials):
        s = seed * 1000 + trial
        t0 = time.perf_counter()
        caps = []
        for k, codes in CODE_SHOTS.items():
            c = capture_station(world, k, seed=s * 10 + k, errors=REALISTIC)
            caps.append(StationCapture(f"{k}/work", str(k), c.rgb, c.depth_m, c.K, c.T_base_camera))
            for j, code in enumerate(codes):
                c = capture_marker(
                    world,
                    k,
                    CODE.format(code),
                    seed=s * 100 + 10 * k + j,
                    errors=REALISTIC,
                    match_stations=[st for st, cs in CODE_SHOTS.items() if code in cs],
                )
                caps.append(
                    StationCapture(f"{k}/{code}", str(k), c.rgb, c.depth_m, c.K, c.T_base_camera)
                )
        t_capture += time.perf_counter() - t0
        for m in methods:
            t0 = time.perf_counter()
            r = stitch_captures(caps, code_size_m=CODE_SIZE_M, method=m)
            t_stitch[m] += time.perf_counter() - t0
            ref = int(r.graph.reference)
            for link in r.links:
                truth = world.T_base_cell(int(link.a)) @ invert_T(world.T_base_cell(int(link.b)))
                links[m].append(_errors(link.T_a_b, truth))
                if link.code_b is not None:
                    p = np.append(link.code_b, 1.0)
                    at_code[m].append(float(np.linalg.norm((link.T_a_b - truth) @ p)))
                if link.ssim is not None:
                    ssim.append(link.ssim)
            for st, T in r.graph.T_ref_base.items():
                if int(st) != ref:
                    truth = world.T_base_cell(ref) @ invert_T(world.T_base_cell(int(st)))
                    stations[m].append(_errors(T, truth))
        print(f"  trial {trial + 1}/{trials}", file=sys.stderr, flush=True)
    out: dict[str, Any] = {"trials": trials, "captures_per_trial": len(caps)}
    for m in methods:
        a, b = np.asarray(links[m]), np.asarray(stations[m])
        out[m] = {
            "link_mm": _pct(list(a[:, 0])),
            "link_mm_at_code": _pct(at_code[m]),
            "link_mrad": _pct(list(a[:, 1])),
            "station_mm": _pct(list(b[:, 0])),
            "station_mrad": _pct(list(b[:, 1])),
            "stitch_s_per_trial": round(t_stitch[m] / trials, 2),
        }
    out["ssim"] = {"min": round(min(ssim), 3), "p50": round(float(np.median(ssim)), 3)}
    out["capture_s_per_trial"] = round(t_capture / trials, 1)
    out["measured_plane_link_errors"] = links["plane"]
    return out


def _side(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    from backend.core.transforms import so3_exp

    poses = []
    for i in range(n):
        T = np.eye(4)
        T[:3, :3] = so3_exp(np.array([0.0, 0.0, 0.03 * i]))
        T[:3, 3] = [1.1 * i, 0.02 * i * i, 0.0]
        poses.append(T)
    return poses


def long_side(samples: list[tuple[float, float]], trials: int, seed: int) -> dict[str, Any]:
    """Part 2: a 15-station side, graph only, with measured and thesis-grade link errors."""
    from backend.core.transforms import invert_T, so3_exp
    from backend.stitching import Link
    from backend.stitching import solve_frame_graph as solve

    rng = np.random.default_rng(seed)
    n = 15

    def unit() -> np.ndarray:
        v = rng.normal(size=3)
        return v / np.linalg.norm(v)

    def noise(kind: str) -> np.ndarray:
        T = np.eye(4)
        if kind == "measured":
            e_m, e_r = samples[int(rng.integers(len(samples)))]
            T[:3, :3] = so3_exp(unit() * e_r)
            T[:3, 3] = unit() * max(e_m - 0.8 * e_r, 0.0)  # the rest of the work-point error
        else:
            T[:3, :3] = so3_exp(rng.normal(scale=0.005, size=3))
            T[:3, 3] = rng.normal(scale=0.0025, size=3)
        return T

    out: dict[str, Any] = {"stations": n, "trials": trials}
    for kind, sigma in (("measured", (0.0007, 0.0012)), ("thesis", (0.0025, 0.005))):
        for skip in (False, True):
            tree, graph = [], []
            for _ in range(trials):
                truth = _side(rng, n)
                pairs = [(i, i + 1) for i in range(n - 1)]
                if skip:
                    pairs += [(i, i + 2) for i in range(n - 2)]
                links = [
                    Link(
                        str(a),
                        str(b),
                        f"{a}-{b}",
                        "plane",
                        invert_T(truth[a]) @ truth[b] @ noise(kind),
                        *sigma,
                        None,
                        0.5,
                    )
                    for a, b in pairs
                ]
                g = solve([str(i) for i in range(n)], links)
                T_ref = invert_T(truth[int(g.reference)])
                for poses, acc in ((g.tree_poses, tree), (g.T_ref_base, graph)):
                    acc.append(
                        max(
                            float(np.linalg.norm((poses[str(i)] - T_ref @ truth[i]) @ WORK_POINT))
                            for i in range(n)
                        )
                    )
            key = f"{kind}_{'chain_and_skip' if skip else 'chain'}"
            out[key] = {"tree_mm": _pct(tree), "graph_mm": _pct(graph)}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=4)
    ap.add_argument("--side-trials", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "hull.json")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    part1 = hull_section(args.trials, args.seed)
    samples = part1.pop("measured_plane_link_errors")
    part2 = long_side(samples, args.side_trials, args.seed)
    result = {"hull_section": part1, "side_15": part2, "wall_s": round(time.perf_counter() - t0, 1)}
    print(f"hull_section, {args.trials} trials, realistic calibration errors")
    print(
        f"{'method':8} {'link mm p50/p95':>16} {'link mrad p50/p95':>18} {'station mm p50/max':>19} {'station mrad p50/max':>21}"
    )
    for m in ("plane", "thesis", "pnp"):
        r = part1[m]
        print(
            f"{m:8} {r['link_mm']['p50']:>7}/{r['link_mm']['p95']:<8} {r['link_mrad']['p50']:>8}/{r['link_mrad']['p95']:<9}"
            f" {r['station_mm']['p50']:>9}/{r['station_mm']['max']:<9} {r['station_mrad']['p50']:>10}/{r['station_mrad']['max']:<10}"
        )
    print(
        f"SSIM of the homographies: {part1['ssim']}; capture {part1['capture_s_per_trial']} s per trial"
    )
    print("15-station side, worst station at the work point [mm] p50 / p95 (tree -> graph):")
    for key, r in part2.items():
        if isinstance(r, dict):
            print(
                f"  {key:24} {r['tree_mm']['p50']}/{r['tree_mm']['p95']} -> {r['graph_mm']['p50']}/{r['graph_mm']['p95']}"
            )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
