"""hull_section end to end: every station captured, planned, scanned, stitched, one hull twin.

``python -m bench.hull_pipeline [--work DIR] [--seed S]``

With the ``hullscan`` commands as an operator runs them and realistic calibration errors
(``--errors realistic``): per station ``sim capture`` (work area) and code shots of the
codes it shares with its neighbours (``--marker``, 0.5 m), ``plan`` of a near-whole-image
region, ``scan``; then ``stitch`` of all captures and ``hull-twin`` of the scans. Against
the simulator's truth: every station's T_ref_base (position error at a work point 0.8 m in
front of its base, rotation error), the hull twin's distance to the true part surface over
its scanned area (RMS, p99; the seams — places within 5 cm of another station's data —
separately), the scanned and un-scanned area. Prints wall time per stage and writes
``bench/results/hull_pipeline.json``. Steps whose output exists in ``--work`` are not rerun.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
HULLSCAN = str(Path(sys.executable).with_name("hullscan"))
CODE = "hullscan:hull_section:{}"
CODE_SIZE_M = 0.12121212
CODE_SHOTS = {0: ("M2", "M3"), 1: ("M2", "M3", "M4"), 2: ("M3", "M4")}
ROI = [[[63, 35], [1215, 35], [1215, 683], [63, 683]]]
WORK_POINT = np.array([0.8, 0.0, 0.0, 1.0])


def _run(args: list[str], done: Path, *, may_fail: bool = False) -> float:
    """Run ``hullscan ARGS`` unless ``done`` exists; wall seconds (0 when skipped).

    A failure ends the benchmark, or with ``may_fail`` leaves ``done`` absent.
    """
    if done.exists():
        return 0.0
    t0 = time.perf_counter()
    res = subprocess.run([HULLSCAN, *args], capture_output=True, text=True, check=False)
    if res.returncode != 0 and not may_fail:
        raise SystemExit(f"hullscan {' '.join(args)} failed ({res.returncode}):\n{res.stderr}")
    return time.perf_counter() - t0


def _errors(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    d = (T_est - T_true) @ WORK_POINT
    R = T_est[:3, :3].T @ T_true[:3, :3]
    return float(np.linalg.norm(d)), float(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=ROOT / "bench" / "results" / "hull_pipeline")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "hull_pipeline.json")
    a = ap.parse_args(argv)
    w = a.work
    w.mkdir(parents=True, exist_ok=True)
    (w / "roi.json").write_text(json.dumps({"polygons": ROI}))
    wall: dict[str, float] = {"capture": 0.0, "plan": 0.0, "scan": 0.0}
    captures = []
    for k, codes in CODE_SHOTS.items():
        cap = w / f"cap{k}"
        common = ["--scene", "hull_section", "--station", str(k), "--errors", "realistic"]
        wall["capture"] += _run(
            ["sim", "capture", *common, "--seed", str(a.seed + k), "--out", str(cap)],
            cap / "camera.json",
        )
        captures.append(cap)
        for j, code in enumerate(codes):
            shot = w / f"cap{k}_{code}"
            seed = str(a.seed + 10 * k + j + 100)
            wall["capture"] += _run(
                [
                    "sim",
                    "capture",
                    *common,
                    "--marker",
                    CODE.format(code),
                    "--match-stations",
                    ",".join(str(st) for st, cs in CODE_SHOTS.items() if code in cs),
                    "--seed",
                    seed,
                    "--out",
                    str(shot),
                ],
                shot / "camera.json",
            )
            captures.append(shot)
        plan = w / f"plan{k}.json"
        wall["plan"] += _run(
            ["plan", "--capture", str(cap), "--roi", str(w / "roi.json"), "--out", str(plan)], plan
        )
        scan = w / f"scan{k}"
        wall["scan"] += _run(
            [
                "scan",
                "--scene",
                "hull_section",
                "--plan",
                str(plan),
                "--station",
                str(k),
                "--out",
                str(scan),
            ],
            scan / "twin.ply",
            may_fail=True,  # a stopped scan writes its summary, no twin: reported below
        )
        print(f"  station {k} done", file=sys.stderr, flush=True)
    stitch = w / "stitch.json"
    args = ["stitch", "--code-size", str(CODE_SIZE_M), "--out", str(stitch)]
    for c in captures:
        args += ["--capture", str(c)]
    stitch.unlink(missing_ok=True)
    wall["stitch"] = _run(args, stitch)
    hull_dir = w / "hull"
    args = ["hull-twin", "--stitch", str(stitch), "--out", str(hull_dir)]
    scanned = [k for k in CODE_SHOTS if (w / f"scan{k}" / "twin.ply").exists()]
    for k in scanned:
        args += ["--scan", f"{k}={w / f'scan{k}'}"]
    (hull_dir / "hull_twin.ply").unlink(missing_ok=True)
    wall["hull_twin"] = _run(args, hull_dir / "hull_twin.ply")
    result = audit(w, stitch, hull_dir)
    result["scans"] = {}
    for k in CODE_SHOTS:
        summary = w / f"scan{k}" / "summary.json"
        sj = json.loads(summary.read_text()) if summary.exists() else {}
        result["scans"][str(k)] = {
            "completed": sj.get("completed"),
            "coverage_fraction": sj.get("coverage_fraction"),
            "stops": [s.get("message") for s in sj.get("stops", [])],
            "real_time_factor": sj.get("real_time_factor"),
        }
    result["wall_s"] = {k: round(v, 1) for k, v in wall.items()}
    result["wall_s"]["total"] = round(sum(wall.values()), 1)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(result, indent=1))
    print(json.dumps(result, indent=1))
    return 0


def audit(w: Path, stitch: Path, hull_dir: Path) -> dict[str, Any]:
    """Station poses and the hull twin against the simulator's truth."""
    from scipy.spatial import cKDTree

    from backend.core.transforms import invert_T
    from backend.formats import StitchDocument
    from backend.reconstruction import distance_to_mesh, load_twin
    from sim.scene import load_scene
    from sim.world import build_world

    world = build_world(load_scene("hull_section"))
    doc = StitchDocument.model_validate_json(stitch.read_bytes())
    ref = int(doc.reference)
    stations = {}
    for s in doc.stations:
        truth = world.T_base_cell(ref) @ invert_T(world.T_base_cell(int(s.station)))
        e_m, e_r = _errors(np.asarray(s.T_ref_base), truth)
        stations[s.station] = {"mm": round(1e3 * e_m, 2), "mrad": round(1e3 * e_r, 2)}
    hull = load_twin(hull_dir / "hull_twin.ply")
    V = np.asarray(hull.mesh.vertices, dtype=np.float64)
    scanned = hull.layers["scanned"] > 0.5
    station = hull.layers["station"]
    d = distance_to_mesh(V[scanned], world.part_mesh_in_base(ref))
    # Seams: scanned vertices within 5 cm of a vertex that carries another station's data.
    seam = np.zeros(len(V), dtype=bool)
    for i in np.unique(station):
        mine, other = station == i, station != i
        if other.any():
            dd, _ = cKDTree(V[other]).query(V[mine], distance_upper_bound=0.05)
            seam[np.flatnonzero(mine)[np.isfinite(dd)]] = True
    ds = d[seam[scanned]]
    summary = json.loads((hull_dir / "hull_twin.json").read_text())
    return {
        "reference": doc.reference,
        "stations": stations,
        "links": [
            {"a": lk.a, "b": lk.b, "marker": lk.marker[-2:], "in_tree": lk.in_tree}
            for lk in doc.links
        ],
        "hull_twin": {
            "rms_mm": round(1e3 * float(np.sqrt(np.mean(d**2))), 3),
            "p99_mm": round(1e3 * float(np.percentile(d, 99)), 3),
            "seam_rms_mm": round(1e3 * float(np.sqrt(np.mean(ds**2))), 3) if len(ds) else None,
            "seam_vertices": len(ds),
            "area_m2": {k: round(v, 4) for k, v in summary["area_m2"].items()},
            "overlap_m2": round(summary["overlap_m2"], 4),
        },
    }


if __name__ == "__main__":
    sys.exit(main())
