"""Plan and scan a region of a simulated part from Python, then check it against ground truth.

The stages of the service's ``plan`` and ``scan`` jobs, called directly: a simulated
capture at a station, a rectangle of about ``W × H`` m of surface around the image centre
planned by the real planner, the force-coupled contact scan on the MuJoCo cell, and the
scan directory (telemetry, A-scans, C-scans, friction maps, twin, summary). The ground
truth the simulator knows is then compared with what the scan measured.

Run::

    .venv/bin/python examples/03_scan/01_scan_roi.py --scene hull_section --size 0.2 0.1 --out /tmp/scan

(about 10 s for that ROI) and look at ``/tmp/scan/summary.json``, ``cscan_*.png``,
``friction.png`` and ``twin.glb``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:  # run as a script: the station planner lives in bench/
    sys.path.insert(0, str(ROOT))


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="hull_section")
    parser.add_argument("--station", default="0")
    parser.add_argument("--size", nargs=2, type=float, default=(0.2, 0.1), metavar=("W", "H"))
    parser.add_argument("--speed", type=float, default=0.03, help="Scan speed [m/s].")
    parser.add_argument("--out", type=Path, default=Path("scan_out"))
    args = parser.parse_args(argv)

    import numpy as np

    from backend.control import ContactScanner, ScanConfig, plan_from_dict, start_configuration
    from backend.reconstruction import distance_to_mesh, write_scan_dir
    from bench.station_plan import plan_station_roi
    from sim.cell import build_cell
    from sim.scan_truth import TruthLog, roi_true_surface, truth_metrics

    planned = plan_station_roi(args.scene, args.station, (args.size[0], args.size[1]))
    plan = plan_from_dict(planned.plan)
    print(f"plan: {len(plan)} waypoints in {planned.plan_time_s:.1f} s")

    # the robot stands where the capture was taken; the scan starts with the approach
    cell = build_cell(args.scene, args.station, q0=start_configuration(plan))
    truth = TruthLog(cell)  # ground truth after every control period (simulator only)
    scanner = ContactScanner(
        cell.robot, cell.lasers, cell.probe, config=ScanConfig(speed_m_s=args.speed)
    )
    t0 = time.perf_counter()
    result = scanner.run(plan)
    print(
        f"scan: {'completed' if result.completed else 'stopped: ' + str(result.stop_reason)}"
        f" in {time.perf_counter() - t0:.1f} s"
    )

    out = write_scan_dir(result, args.out)
    tel = result.recorder.telemetry()
    roi = roi_true_surface(cell, planned.capture, planned.roi_polygon_px)
    checks: dict[str, Any] = truth_metrics(cell, tel, truth, roi)
    if out.twin is not None:
        scanned = out.twin.layers["scanned"] > 0.5
        d = distance_to_mesh(np.asarray(out.twin.mesh.vertices)[scanned], cell.mesh_base)
        checks["twin_rms_mm"] = float(np.sqrt(np.mean(d**2))) * 1e3
    s = out.summary
    report = {
        "scan_dir": str(out.directory),
        "measured": {
            k: s[k]
            for k in (
                "coverage_fraction",
                "force_mean_n",
                "force_std_n",
                "probe_offset_std_mm",
                "real_time_factor",
            )
            if k in s
        },
        "ground_truth": checks,
    }
    print(json.dumps(report, indent=1))
    return report


if __name__ == "__main__":
    main()
