"""A whole hull_section station as an operator runs it, audited against the simulator's truth.

``python -m bench.hull_acceptance [--station 0] [--roi U0 V0 U1 V1] [--speed 0.03]
[--out DIR]`` runs the README workflow with the ``hullscan`` command itself — ``sim
capture`` of the station, ``plan`` of a near-whole-image region (pixels [63, 35]–[1215,
683] by default), ``scan`` from the capture configuration through the planned approach —
then checks the scan's telemetry against the true scene:

- start: the first control period is at the capture configuration;
- no teleport: no joint moves faster than its speed limit in any control period;
- joint ranges: every configuration of the capture, plan and scan within them;
- no collision in the cell: every telemetry configuration (every period where any joint
  moved ≥ 0.005 rad since the last one checked) exactly clear of the true part,
  obstacles and floor (``sim.truth.TruthChecker``, margin 0; the tool's contact patch about
  the tcp left out while the tcp is within 5 cm of the part) and of itself;
- contact: the share of the scan path's length with the F/T sensor pressing (> 5 N);
- coverage: the share of the region's true surface (the region's pixels every 6 px cast
  onto the true part) within half the probe aperture of the in-contact tcp path.

Prints a table and writes ``bench/results/hull_acceptance_s{K}.json``.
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
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from backend.formats import PlanDocument, RoiDocument  # noqa: E402

HULLSCAN = str(Path(sys.executable).with_name("hullscan"))
GOALS = {"contact_fraction": 0.98, "coverage_fraction": 0.97}


def _run(args: list[str]) -> tuple[str, float]:
    t0 = time.perf_counter()
    res = subprocess.run([HULLSCAN, *args], capture_output=True, text=True, check=False)
    dt = time.perf_counter() - t0
    if res.returncode != 0:
        raise SystemExit(f"hullscan {' '.join(args)} failed ({res.returncode}):\n{res.stderr}")
    return res.stdout + res.stderr, dt


def audit(station: int, cap_dir: Path, roi: list[list[float]], scan_dir: Path) -> dict[str, Any]:
    """The checks of the module docstring on a finished scan directory."""
    from scipy.spatial import cKDTree

    from backend.perception import Roi
    from backend.robot import UR10E, load_tool_calibration
    from sim.capture import read_capture
    from sim.plan_audit import cast_region
    from sim.scene import load_scene
    from sim.truth import TruthChecker
    from sim.world import build_world

    world = build_world(load_scene("hull_section"))
    cap = read_capture(cap_dir)
    tel = np.load(scan_dir / "telemetry.npz")
    q, t, T = tel["q"], tel["t"], tel["T_base_tcp"]
    stage, contact = tel["stage"], tel["contact"].astype(bool)
    out: dict[str, Any] = {"periods": len(t), "sim_time_s": float(t[-1] - t[0])}
    out["start_error_rad"] = float(np.abs(q[0] - cap.joint_positions).max())
    dt = np.diff(t)
    rate = np.abs(np.diff(q, axis=0)) / (UR10E.v_max * dt[:, None])
    out["max_joint_speed_ratio"] = float(rate.max())
    out["in_ranges"] = bool(np.all(q >= UR10E.q_min - 1e-9) and np.all(q <= UR10E.q_max + 1e-9))
    # exact collisions along the telemetry
    keep = [0]
    for i in range(1, len(q)):
        if np.abs(q[i] - q[keep[-1]]).max() >= 0.005:
            keep.append(i)
    keep.append(len(q) - 1)
    idx = np.unique(keep)
    tc = TruthChecker(world, station)
    mesh = world.part_mesh_in_base(station)
    import trimesh

    _, dist, _ = trimesh.proximity.closest_point(mesh, T[idx, :3, 3])
    near = dist <= 0.05
    hit = np.zeros(idx.size, dtype=bool)
    far = np.nonzero(~near)[0]
    if far.size:
        hit[far] = tc.collides(q[idx[far]])
    close = np.nonzero(near)[0]
    if close.size:
        hit[close] = tc.collides(q[idx[close]], patch_centers=T[idx[close], :3, 3])
    out["configurations_checked"] = int(idx.size)
    out["colliding_configurations"] = int(hit.sum())
    out["first_collision_t_s"] = float(t[idx[hit][0]]) if hit.any() else None
    # contact along the scan path
    scan = stage == 3
    p = T[:, :3, 3]
    step = np.linalg.norm(np.diff(p, axis=0), axis=1)
    both_scan = scan[1:] & scan[:-1]
    held = both_scan & contact[1:] & contact[:-1]
    out["scan_path_m"] = float(step[both_scan].sum())
    out["contact_fraction"] = float(step[held].sum() / max(step[both_scan].sum(), 1e-12))
    # coverage of the region's true surface
    mask = Roi(tuple(np.asarray(r, dtype=np.float64) for r in roi)).mask(cap.width, cap.height)
    pts, _, _ = cast_region(world, station, cap, mask, 6)
    path = p[scan & contact]
    d, _ = cKDTree(path).query(pts, k=1)
    half = 0.5 * float(min(load_tool_calibration("cw_probe").probe_face_size))
    out["region_points"] = len(pts)
    out["coverage_fraction"] = float(np.mean(d <= half))
    return out


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--station", type=int, default=0)
    ap.add_argument("--roi", type=float, nargs=4, default=(63, 35, 1215, 683))
    ap.add_argument("--speed", type=float, default=0.03, help="Scan speed [m/s].")
    ap.add_argument("--out", type=Path, default=None, help="Work directory (default: temp).")
    a = ap.parse_args(argv)
    import tempfile

    work = a.out or Path(tempfile.mkdtemp(prefix="hull_acceptance_"))
    work.mkdir(parents=True, exist_ok=True)
    k = str(a.station)
    u0, v0, u1, v1 = a.roi
    poly = [[[u0, v0], [u1, v0], [u1, v1], [u0, v1]]]
    (work / "roi.json").write_text(RoiDocument(polygons=poly).model_dump_json())
    cap, plan, scan = work / "cap", work / "plan.json", work / "scan"
    res: dict[str, Any] = {"station": a.station, "roi_px": list(a.roi), "speed_m_s": a.speed}
    _, res["capture_wall_s"] = _run(
        ["sim", "capture", "--scene", "hull_section", "--station", k, "--out", str(cap)]
    )
    text, res["plan_wall_s"] = _run(
        ["plan", "--capture", str(cap), "--roi", str(work / "roi.json"), "--out", str(plan)]
    )
    print(text.strip())
    doc = PlanDocument.model_validate_json(plan.read_text())
    res["plan"] = {
        key: doc.meta[key]
        for key in (
            "n_waypoints",
            "n_raster_waypoints",
            "rejection_breakdown",
            "n_chains",
            "n_transfers",
            "n_reconfigurations",
            "planned_fraction",
            "estimated_duration_s",
        )
    }
    res["plan"]["timings_ms"] = doc.timings_ms
    qs = [np.asarray(doc.joint_path)]
    if doc.approach is not None:
        qs.append(np.asarray(doc.approach.path))
    qs += [np.asarray(tr.path) for tr in doc.transfers]
    from backend.robot import UR10E

    Q = np.concatenate(qs)
    res["plan_in_ranges"] = bool(
        np.all(UR10E.q_min - 1e-9 <= Q) and np.all(UR10E.q_max + 1e-9 >= Q)
    )
    text, res["scan_wall_s"] = _run(
        [
            "scan",
            "--scene",
            "hull_section",
            "--station",
            k,
            "--plan",
            str(plan),
            "--out",
            str(scan),
            "--speed",
            str(a.speed),
        ]
    )
    res["scan_summary"] = {
        key: v
        for key, v in json.loads((scan / "summary.json").read_text()).items()
        if key
        in (
            "completed",
            "coverage_fraction",
            "force_mean_n",
            "force_std_n",
            "probe_offset_std_mm",
            "real_time_factor",
            "stops",
        )
    }
    res["audit"] = audit(a.station, cap, poly, scan)
    au = res["audit"]
    rows = [
        (
            "waypoints kept / raster",
            f"{doc['meta']['n_waypoints']} / {doc['meta']['n_raster_waypoints']}",
        ),
        ("chains / transfers", f"{doc['meta']['n_chains']} / {doc['meta']['n_transfers']}"),
        ("planned share of region", f"{doc['meta']['planned_fraction']:.4f}"),
        (
            "plan wall [s]",
            f"{res['plan_wall_s']:.1f} (make_plan {doc['timings_ms']['total'] / 1e3:.2f})",
        ),
        ("scan completed", str(res["scan_summary"].get("completed"))),
        ("sim time / scan wall [s]", f"{au['sim_time_s']:.0f} / {res['scan_wall_s']:.0f}"),
        ("start error [rad]", f"{au['start_error_rad']:.2e}"),
        ("max joint speed / limit", f"{au['max_joint_speed_ratio']:.3f} (teleport > 1)"),
        ("joint ranges plan / scan", f"{res['plan_in_ranges']} / {au['in_ranges']}"),
        (
            "colliding configs (exact)",
            f"{au['colliding_configurations']} of {au['configurations_checked']}",
        ),
        (
            "contact of scan path",
            f"{au['contact_fraction']:.4f} (goal ≥ {GOALS['contact_fraction']})",
        ),
        (
            "coverage of region",
            f"{au['coverage_fraction']:.4f} (goal ≥ {GOALS['coverage_fraction']})",
        ),
    ]
    print(f"hull_section station {a.station}, region {a.roi}")
    for name, v in rows:
        print(f"  {name:<28} {v}")
    res["pass"] = bool(
        res["scan_summary"].get("completed")
        and au["start_error_rad"] < 1e-4
        and au["max_joint_speed_ratio"] <= 1.0 + 1e-6
        and au["in_ranges"]
        and res["plan_in_ranges"]
        and au["colliding_configurations"] == 0
        and au["contact_fraction"] >= GOALS["contact_fraction"]
        and au["coverage_fraction"] >= GOALS["coverage_fraction"]
    )
    print("  PASS" if res["pass"] else "  FAIL")
    dest = ROOT / "bench" / "results" / f"hull_acceptance_s{a.station}.json"
    dest.parent.mkdir(parents=True, exist_ok=True)
    dest.write_text(json.dumps(res, indent=2, default=float))
    print(f"wrote {dest} (work dir {work})")
    return res


if __name__ == "__main__":
    main()
