"""CSFA in the simulated cell: simulated time, points and coverage against the thesis.

Runs the fill on ``aerofoil`` at 30 mm (thesis ch. 3.5.4: 7 min 30 s of real robot time)
and on ``bowl`` with the Eq. 3.11b voxel and with voxel = spacing (Fig. 3.13), in the
same run; coverage is the share of the measurable, reachable true surface
(:func:`sim.csfa_run.measurable_reachable`) within 0.75 × spacing of a found point.
Ratios: simulated time / 450 s (thesis) and coverage(voxel = spacing) / coverage(Eq. 3.11b).

Run: ``.venv/bin/python bench/csfa.py`` (prints a table, writes bench/results/csfa.json).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from backend.csfa import CsfaConfig
from sim.csfa_run import (
    cell_collision_rule,
    csfa_cell,
    measurable_reachable,
    run_in_cell,
    truth_errors,
)

RESULTS = Path(__file__).parent / "results" / "csfa.json"
THESIS_AEROFOIL_S = 450.0
CASES: list[tuple[str, str, list[float], dict[str, Any]]] = [
    ("aerofoil 30 mm", "aerofoil", [0.8, 0.0, 0.21], {"spacing_m": 0.03, "reference": (0, 1, 0)}),
    ("bowl 40 mm Eq. 3.11b", "bowl", [0.75, 0.0, 0.05], {"spacing_m": 0.04, "kappa_max": 3.0}),
    (
        "bowl 40 mm voxel = spacing",
        "bowl",
        [0.75, 0.0, 0.05],
        {"spacing_m": 0.04, "kappa_max": 3.0, "voxel_m": 0.04},
    ),
]


def run_case(scene: str, start: list[float], kw: dict[str, Any]) -> dict[str, Any]:
    """One fill with its figures."""
    cell = csfa_cell(scene, 0, seed=1, start_point=start)
    cfg = CsfaConfig(**kw)
    t0 = time.perf_counter()
    res = run_in_cell(cell, start, config=cfg)
    wall = time.perf_counter() - t0
    pts, face = trimesh.sample.sample_surface(cell.mesh_base, 4000, seed=7)
    up = cell.mesh_base.face_normals[face][:, 2] > 0.3
    pts = pts[up]
    ok = measurable_reachable(
        cell, pts, cell.true_normals_base(pts), cfg, res.q[0], free=cell_collision_rule(cell)
    )
    d, _ = cKDTree(res.p).query(pts[ok])
    return {
        "n_points": len(res.p),
        "sim_time_s": res.sim_time_s,
        "wall_s": wall,
        "coverage": float(np.mean(d <= 0.75 * cfg.spacing_m)),
        "voxel_m": res.voxel_m,
        "stopped_because": res.stopped_because,
        **truth_errors(cell, res.p, res.n),
    }


def main() -> None:
    rows = {name: run_case(scene, start, kw) for name, scene, start, kw in CASES}
    a = rows["aerofoil 30 mm"]
    ratios = {
        "aerofoil_sim_time_over_thesis": a["sim_time_s"] / THESIS_AEROFOIL_S,
        "bowl_coverage_voxel_spacing_over_eq311b": rows["bowl 40 mm voxel = spacing"]["coverage"]
        / max(rows["bowl 40 mm Eq. 3.11b"]["coverage"], 1e-9),
    }
    print(
        f"{'case':30s} {'points':>7s} {'sim [s]':>8s} {'wall [s]':>8s} {'coverage':>9s} "
        f"{'dist max [mm]':>13s} {'normal max [deg]':>16s}"
    )
    for name, r in rows.items():
        print(
            f"{name:30s} {r['n_points']:7d} {r['sim_time_s']:8.1f} {r['wall_s']:8.1f} "
            f"{r['coverage']:9.4f} {r['dist_max_m'] * 1e3:13.3f} {r['normal_err_max_deg']:16.3f}"
        )
    for k, v in ratios.items():
        print(f"{k}: {v:.3f}")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({"cases": rows, "ratios": ratios}, indent=2) + "\n")


if __name__ == "__main__":
    main()
