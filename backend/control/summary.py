"""Scan-level numbers computed from the telemetry alone (no ground truth)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from backend.core.arrays import F64

from .recorder import STAGES
from .scanner import ScanResult

SCAN = STAGES.index("scan")


def laser_normal_error_deg(laser_points_base: F64, T_base_tcp: F64) -> F64:
    """Angle (N,) [deg] between tool z and the inward laser-plane normal; NaN without 3 returns."""
    lp = laser_points_base
    n = np.cross(lp[:, 1] - lp[:, 0], lp[:, 2] - lp[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    z = T_base_tcp[:, :3, 2]
    c = np.abs((n * z).sum(axis=1))
    return np.asarray(np.degrees(np.arccos(np.clip(c, 0.0, 1.0))), dtype=np.float64)


def path_contact_fraction(positions: F64, contact: NDArray[np.bool_]) -> float:
    """Fraction of the travelled path length (N positions) covered in contact."""
    if len(positions) < 2:
        return float("nan")
    seg = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    total = float(seg.sum())
    if total <= 0.0:
        return float("nan")
    both = contact[1:] & contact[:-1]
    return float(seg[both].sum() / total)


def scan_summary(result: ScanResult) -> dict[str, Any]:
    """Summary values of a run (see docs/scan-format.md)."""
    tel = result.recorder.telemetry()
    t = tel["t"]
    scan = tel["stage"] == SCAN
    f = -tel["wrench"][:, 2]
    fs = f[scan & tel["contact"]]
    err = laser_normal_error_deg(tel["laser_points"][scan], tel["T_base_tcp"][scan])
    err = err[np.isfinite(err)]
    sim_time = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    stops = []
    if result.stop_reason is not None:
        stops.append(
            {"reason": result.stop_reason, "message": result.stop_message, "t_s": float(t[-1])}
        )
    compute = tel["loop_compute_s"][scan]
    return {
        "completed": result.completed,
        "n_waypoints": len(result.plan),
        "waypoints_reached": int(result.reached.sum()),
        "coverage_fraction": float(result.reached.mean()) if len(result.reached) else 0.0,
        "path_contact_fraction": path_contact_fraction(
            tel["T_base_tcp"][scan, :3, 3], tel["contact"][scan]
        ),
        "force_mean_n": float(fs.mean()) if fs.size else float("nan"),
        "force_std_n": float(fs.std()) if fs.size else float("nan"),
        "normal_error_deg_p95": float(np.percentile(err, 95)) if err.size else float("nan"),
        "laser_valid_fraction": float(np.isfinite(tel["laser_points"][scan, :, 0]).mean())
        if scan.any()
        else 0.0,
        "sim_time_s": sim_time,
        "wall_time_s": result.wall_time_s,
        "real_time_factor": sim_time / result.wall_time_s
        if result.wall_time_s > 0
        else float("nan"),
        "control_compute_mean_s": float(compute.mean()) if compute.size else float("nan"),
        "control_compute_p99_s": float(np.percentile(compute, 99))
        if compute.size
        else float("nan"),
        "n_samples": len(t),
        "n_ascans": len(result.recorder.ascans),
        "stops": stops,
    }
