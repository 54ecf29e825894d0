"""The scan output directory: telemetry, A-scans, C-scans, friction maps, twin, summary.

Layout (docs/scan-format.md)::

    telemetry.npz      t, q, T_base_tcp, wrench, contact, laser_points, waypoint, stage, twist
    ascans.npz         samples, T_base_tcp, t, waypoint, segment, sample_rate_hz, frequency_hz
    cscan_<kind>.npz   image, count, origin_m, cell_m, T_base_map, unit, display_range, gates
    cscan_<kind>.png   heat map (fixed scale), axes in mm, colour bar, un-scanned transparent
    gates.json         the resolved gate set, gain, material and velocity
    indications.json   thresholded regions of the thickness and amplitude maps
    friction.npz/.png  μ map; friction_relative.* the per-line relative map
    twin.ply / .glb    mesh with NDT layers
    summary.json       the numbers
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from backend.control import STAGES, ScanResult, scan_summary
from backend.ndt import (
    GateSet,
    cscan_grid,
    friction_coefficient,
    line_statistics,
    relative_to_line,
)

from .errors import ReconstructionError
from .indications import IndicationRules
from .surface_map import SurfaceFrame, fit_surface_frame
from .twin import Twin, build_twin, surface_points
from .ut_maps import PROBE_FACE_M, CScanLayer, UtGateConfig, UtValues, grid_geometry
from .ut_outputs import ScaleRanges, UtOutputs, process_ut, save_layer, ut_summary, write_ut_outputs

SCAN = STAGES.index("scan")


@dataclass
class ScanOutputs:
    """What :func:`write_scan_dir` wrote.

    Attributes:
        directory: The scan directory.
        summary: The summary document.
        files: Name → path of every file written.
        layers: C-scan and friction layers.
        frame: The 2D map frame of the surface.
        ut: Gate values per A-scan, or None without A-scans.
        ut_outputs: Gates, maps and indications of the A-scans, or None without them.
        twin: The digital twin, or None if it could not be built.
    """

    directory: Path
    summary: dict[str, Any]
    files: dict[str, Path] = field(default_factory=dict)
    layers: list[CScanLayer] = field(default_factory=list)
    frame: SurfaceFrame | None = None
    ut: UtValues | None = None
    ut_outputs: UtOutputs | None = None
    twin: Twin | None = None


def _json_safe(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _json_safe(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_json_safe(x) for x in v]
    if isinstance(v, float | np.floating):
        return None if not math.isfinite(float(v)) else float(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


def write_scan_dir(
    result: ScanResult,
    out_dir: str | Path,
    *,
    cell_m: float = 0.002,
    ut_config: UtGateConfig | None = None,
    gates: GateSet | None = None,
    material: str | None = None,
    scales: ScaleRanges | None = None,
    rules: IndicationRules | None = None,
    probe_face_m: float = PROBE_FACE_M,
    extra_summary: dict[str, Any] | None = None,
    twin: bool = True,
) -> ScanOutputs:
    """Process a run into its output directory (see the module docstring).

    Args:
        result: The run.
        out_dir: Directory (created).
        cell_m: C-scan / friction cell edge [m].
        ut_config: Probe delay line and automatic-gate rules.
        gates: UT gate set (``None`` gates resolve from the A-scans).
        material: The part's material (``backend.ndt.MATERIALS``); without it there is no
            thickness map (``regate`` adds it later).
        scales: User colour ranges by map kind (display units).
        rules: When the maps call indications.
        probe_face_m: Probe face width [m] (the C-scan footprint; un-scanned = farther
            than half of it).
        extra_summary: Merged into summary.json (e.g. ground-truth metrics, job ids).
        twin: Build and export the digital twin.

    Raises:
        NdtError: An unknown material or a gate outside the A-scan window.
    """
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    out = ScanOutputs(directory=d, summary=scan_summary(result))
    tel = result.recorder.telemetry()
    np.savez_compressed(d / "telemetry.npz", **tel)  # type: ignore[arg-type]
    out.files["telemetry.npz"] = d / "telemetry.npz"
    asc = result.recorder.ascan_arrays()
    if len(asc["samples"]):
        np.savez_compressed(d / "ascans.npz", **asc)  # type: ignore[arg-type]
        out.files["ascans.npz"] = d / "ascans.npz"

    scan = (tel["stage"] == SCAN) & tel["contact"]
    if scan.sum() >= 3:
        T = tel["T_base_tcp"][scan]
        frame = fit_surface_frame(T[:, :3, 3], T[:, :3, 0], -T[:, :3, 2].mean(axis=0))
        out.frame = frame
        origin, shape = grid_geometry(frame.to_2d(T[:, :3, 3]), cell_m, margin_m=probe_face_m / 2)
        out.summary["map"] = {
            "cell_m": cell_m,
            "origin_m": origin.tolist(),
            "shape": list(shape),
            "T_base_map": frame.T_base_map.tolist(),
        }
        if len(asc["samples"]):
            uo = process_ut(
                asc,
                frame,
                origin_m=origin,
                shape=shape,
                cell_m=cell_m,
                gates=gates,
                material_name=material,
                cfg=ut_config,
                face_m=probe_face_m,
                rules=rules,
            )
            out.ut, out.ut_outputs = uo.readings, uo
            off = uo.readings.offset_m[np.isfinite(uo.readings.offset_m)]
            out.summary["probe_offset_mean_mm"] = float(off.mean() * 1e3) if off.size else None
            out.summary["probe_offset_std_mm"] = float(off.std() * 1e3) if off.size else None
            out.layers.extend(uo.layers)
            out.files.update(
                write_ut_outputs(d, uo, frame, scales=scales, rules=rules, cfg=ut_config)
            )
            out.summary["ut"] = ut_summary(uo)
        else:
            out.summary["probe_offset_std_mm"] = None
        mu = friction_coefficient(tel["wrench"][scan])
        line = result.plan.segment[np.clip(tel["waypoint"][scan], 0, len(result.plan) - 1)]
        rel = relative_to_line(mu, line)
        p2 = frame.to_2d(T[:, :3, 3])
        for name, vals, unit in (("friction", mu, "1"), ("friction_relative", rel, "1")):
            g = cscan_grid(p2, vals, cell_m, origin_m=origin, shape=shape)
            out.layers.append(CScanLayer(name, unit, g))
            out.files.update(save_layer(d, name, g, frame, unit, scales=scales))
        fin = mu[np.isfinite(mu)]
        out.summary["friction_mean"] = float(fin.mean()) if fin.size else None
        out.summary["friction_lines"] = {str(k): v for k, v in line_statistics(mu, line).items()}
        if twin:
            try:
                out.twin = _twin(result, tel, scan, asc, out, probe_face_m)
                ply, glb = out.twin.export(d)
                out.files["twin.ply"], out.files["twin.glb"] = ply, glb
                out.summary["twin"] = {
                    "vertices": len(out.twin.mesh.vertices),
                    "faces": len(out.twin.mesh.faces),
                    "scanned_vertex_fraction": float(out.twin.layers["scanned"].mean()),
                }
            except ReconstructionError as exc:
                out.summary["twin"] = {"error": exc.message}
    else:
        out.summary["probe_offset_std_mm"] = None
    if extra_summary:
        out.summary.update(extra_summary)
    out.summary = _json_safe(out.summary)
    (d / "summary.json").write_text(json.dumps(out.summary, indent=2))
    out.files["summary.json"] = d / "summary.json"
    return out


def _twin(
    result: ScanResult,
    tel: dict[str, NDArray[Any]],
    scan: NDArray[np.bool_],
    asc: dict[str, NDArray[Any]],
    out: ScanOutputs,
    probe_face_m: float,
) -> Twin:
    pts, nrm = surface_points(tel["laser_points"], tel["T_base_tcp"], scan)
    # Planned waypoints the probe never covered become part of the mesh (marked un-scanned).
    path = tel["T_base_tcp"][scan, :3, 3]
    if len(path):
        from scipy.spatial import cKDTree

        dist, _ = cKDTree(path).query(result.plan.points_base)
        far = dist > probe_face_m
        pts = np.concatenate([pts, result.plan.points_base[far]])
        nrm = np.concatenate([nrm, result.plan.normals_base[far]])
    grids = {lay.kind: lay.grid for lay in out.layers}
    labels = out.ut_outputs.labels if out.ut_outputs is not None else None
    return build_twin(
        pts,
        nrm,
        probe_path_base=path,
        probe_half_width_m=probe_face_m / 2,
        grids=grids,
        frame=out.frame,
        indication_labels=labels,
        color_by="amplitude" if out.ut is not None else "friction",
    )
