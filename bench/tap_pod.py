"""Probability of detection of back-drilled squares by tap scans (hit/miss, MIL-HDBK-1823A style).

Populations of square back-drilled defects of edge 20–150 mm (log-uniform) and depth 1–10 mm
in a simulated hull laminate (15 mm GFRP skin thinning 1.5 mm mid-bay on 40 mm foam,
stiffeners 40 mm wide every 200 mm), one defect per 0.5 × 0.5 m panel at a random place and a
random grid offset, tapped on a 50 × 20 mm grid with :class:`sim.ndt.SimTapTester` (the tap
model alone, no robot), mapped and judged by :func:`backend.ndt.tapmaps.tap_maps`. A hit: an
indication of the metric whose centre lies within max(a/2, 25 mm) of the defect's centre.
Per depth and metric a log-odds model P(hit | a) = 1/(1 + exp(−(β0 + β1 ln a))) is fitted by
maximum likelihood; a90/95 is the upper one-sided 95 % bound of a90 by the delta method on
the fit's covariance (1823A's Wald bound). False calls: indications farther than that from a
defect, per m² of defect-free panels.

Run: ``python -m bench.tap_pod [--trials 12] [--clean 8] [--seed 0] [--out bench/results/tap_pod.json]``.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import optimize

from backend.ndt import TapMapConfig, tap_maps
from sim.ndt import SimTapTester
from sim.structure import GFRP, DefectKind, LocalStructure

PANEL_M = 0.5
DEPTHS_M = (0.001, 0.002, 0.005, 0.010)
METRICS = ("tau", "q", "q_full", "E")


@dataclass(frozen=True)
class Panel:
    """A flat hull panel in its own frame (z = 0 the outer surface), one square defect or none."""

    centre: tuple[float, float] | None
    edge_m: float
    depth_m: float
    stiffener_x: tuple[float, ...] = (0.05, 0.25, 0.45)
    stiffener_width_m: float = 0.04
    skin_m: float = 0.015
    thinning_m: float = 0.0015
    core_m: float = 0.04

    def structure(self, points: NDArray[np.float64]) -> LocalStructure:
        xy = points[:, :2]
        n = xy.shape[0]
        dist = np.min(np.abs(xy[:, :1] - np.asarray(self.stiffener_x)[None]), axis=1)
        half = self.stiffener_width_m / 2
        stiff = np.clip(half + 0.0025 - dist, 0.0, 0.005) / 0.005
        bay = np.clip((dist - half) / (0.1 - half), 0.0, 1.0)
        thickness = self.skin_m - self.thinning_m * np.sin(np.pi * bay / 2) ** 2
        core = np.where(stiff < 1.0, self.core_m, 0.0)
        depth = np.full(n, np.nan)
        kind = np.zeros(n, dtype=np.int8)
        if self.centre is not None:
            inside = np.all(np.abs(xy - np.asarray(self.centre)) <= self.edge_m / 2, axis=1)
            depth[inside] = self.depth_m
            kind[inside] = int(DefectKind.back_drilled)
            thickness = np.where(inside, np.minimum(thickness, self.depth_m), thickness)
            core = np.where(inside, 0.0, core)
            stiff = np.where(inside, 0.0, stiff)
        return LocalStructure(GFRP, thickness, depth, kind, stiff, core)


def grid_poses(rng: np.random.Generator, step: float = 0.02, spacing: float = 0.05) -> Any:
    """Tool poses (N, 4, 4) of a snake grid over the panel (tool z into the part)."""
    ox, oy = rng.uniform(0, step), rng.uniform(0, spacing)
    xs = np.arange(ox, PANEL_M, step)
    ys = np.arange(oy, PANEL_M, spacing)
    pts = [(x, y) for j, y in enumerate(ys) for x in (xs if j % 2 == 0 else xs[::-1])]
    T = np.tile(np.diag([1.0, -1.0, -1.0, 1.0]), (len(pts), 1, 1))
    T[:, :2, 3] = np.asarray(pts)
    return T


def tap_panel(panel: Panel, rng: np.random.Generator) -> Any:
    """The maps of one tapped panel."""
    T = grid_poses(rng)
    tester = SimTapTester(lambda: T[0], panel.structure, rng=rng)
    sig = tester.tap_at(T)
    n = np.tile([0.0, 0.0, 1.0], (T.shape[0], 1))
    return tap_maps(
        T[:, :3, 3],
        n,
        sig.force_n,
        sig.sound,
        sample_rate_hz=tester.sample_rate_hz,
        config=TapMapConfig(metrics=METRICS),
    )


def fit_pod(a: NDArray[np.float64], hit: NDArray[np.bool_]) -> dict[str, Any]:
    """Log-odds hit/miss fit on ln a: β, a50, a90 and a90/95 [m] (None where it cannot be fitted)."""
    x = np.log(a)
    y = hit.astype(np.float64)
    if y.all() or not y.any():
        return {
            "beta": None,
            "a90_m": None,
            "a90_95_m": None,
            "note": "all hit" if y.all() else "all missed",
        }

    def nll(b: NDArray[np.float64]) -> float:
        z = b[0] + b[1] * x
        return float(np.sum(np.logaddexp(0.0, z) - y * z))

    res = optimize.minimize(nll, np.array([0.0, 1.0]), method="BFGS")
    b = res.x
    p = 1.0 / (1.0 + np.exp(-(b[0] + b[1] * x)))
    X = np.column_stack([np.ones_like(x), x])
    info = X.T @ (X * (p * (1 - p))[:, None])
    if b[1] <= 0 or np.linalg.cond(info) > 1e12:
        return {"beta": b.tolist(), "a90_m": None, "a90_95_m": None, "note": "no size trend"}
    cov = np.linalg.inv(info)
    ln_a90 = (np.log(9.0) - b[0]) / b[1]
    g = np.array([-1.0 / b[1], -(np.log(9.0) - b[0]) / b[1] ** 2])
    se = float(np.sqrt(g @ cov @ g))
    upper = ln_a90 + 1.645 * se
    return {
        "beta": b.tolist(),
        "a50_m": float(np.exp(-b[0] / b[1])),
        "a90_m": float(np.exp(ln_a90)),
        "a90_95_m": float(np.exp(upper)) if upper < np.log(10.0) else None,
        "note": "" if upper < np.log(10.0) else "a90/95 unbounded (too few trials)",
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=12, help="defects per depth")
    ap.add_argument("--clean", type=int, default=8, help="defect-free panels")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("bench/results/tap_pod.json"))
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    for depth in DEPTHS_M:
        for _ in range(args.trials):
            a = float(np.exp(rng.uniform(np.log(0.02), np.log(0.15))))
            c = tuple(rng.uniform(0.1, PANEL_M - 0.1, 2))
            maps = tap_panel(Panel((float(c[0]), float(c[1])), a, depth), rng)
            r = max(a / 2, 0.025)
            hits = {
                m: any(
                    i.metric == m and np.linalg.norm(i.p[:2] - np.asarray(c)) <= r
                    for i in maps.indications
                )
                for m in METRICS
            }
            rows.append({"depth_m": depth, "edge_m": a, **{f"hit_{m}": h for m, h in hits.items()}})
    false_calls = dict.fromkeys(METRICS, 0)
    for _ in range(args.clean):
        maps = tap_panel(Panel(None, 0.0, 0.0), rng)
        for i in maps.indications:
            false_calls[i.metric] += 1
    area = args.clean * PANEL_M**2
    table: dict[str, Any] = {}
    print(f"{'depth':>6} {'metric':>7} {'hits':>7} {'a90 mm':>8} {'a90/95 mm':>10}  note")
    for depth in DEPTHS_M:
        sel = [r for r in rows if r["depth_m"] == depth]
        edges = np.array([r["edge_m"] for r in sel], dtype=np.float64)
        for m in METRICS:
            hit = np.array([r[f"hit_{m}"] for r in sel], dtype=bool)
            fit = fit_pod(edges, hit)
            table[f"{depth * 1e3:g}mm/{m}"] = {"hits": int(hit.sum()), "n": int(hit.size), **fit}
            a90 = "-" if fit["a90_m"] is None else f"{fit['a90_m'] * 1e3:.0f}"
            a9095 = "-" if fit["a90_95_m"] is None else f"{fit['a90_95_m'] * 1e3:.0f}"
            print(
                f"{depth * 1e3:5.0f}mm {m:>7} {hit.sum():3d}/{hit.size:<3d} {a90:>8} {a9095:>10}  {fit['note']}"
            )
    fc = {m: false_calls[m] / area for m in METRICS}
    print("false calls per m² (defect-free, stiffened):", {m: round(v, 2) for m, v in fc.items()})
    wall = time.perf_counter() - t0
    print(f"wall {wall:.1f} s")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps(
            {
                "trials": rows,
                "pod": table,
                "false_calls_per_m2": fc,
                "wall_s": wall,
                "seed": args.seed,
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
