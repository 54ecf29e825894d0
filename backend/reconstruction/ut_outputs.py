"""The UT products of a scan directory, made from its stored A-scans (scan and ``regate``).

From ``ascans.npz``, the map frame and grid, a gate set and the part's material:
``cscan_<kind>.npz/.png`` (filled over the probe face, calibrated, fixed scales; every
``.npz`` records the resolved gates), ``gates.json`` and ``indications.json``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from backend.ndt import CScanGrid, GateSet, UtReadings, material, scale_for

from .heatmap import render_layer
from .indications import IndicationRules, find_indications
from .surface_map import SurfaceFrame
from .ut_maps import PROBE_FACE_M, CScanLayer, UtGateConfig, gate_scan, ut_cscans

ScaleRanges = dict[str, tuple[float, float]]
"""Map kind → user colour range (vmin, vmax) in display units (e.g. mm, % FSH)."""


@dataclass
class UtOutputs:
    """What :func:`process_ut` made.

    Attributes:
        readings: Per A-scan values.
        gates: The resolved gate set.
        material: Material name, or None (no thickness map).
        layers: UT C-scan layers.
        indications: ``indications.json`` entries.
        labels: (H, W) indication id per cell (0 = none), or None.
    """

    readings: UtReadings
    gates: GateSet
    material: str | None
    layers: list[CScanLayer] = field(default_factory=list)
    indications: list[dict[str, Any]] = field(default_factory=list)
    labels: NDArray[np.int64] | None = None


def process_ut(
    asc: dict[str, Any],
    frame: SurfaceFrame,
    *,
    origin_m: Any,
    shape: tuple[int, int],
    cell_m: float,
    gates: GateSet | None = None,
    material_name: str | None = None,
    cfg: UtGateConfig | None = None,
    face_m: float = PROBE_FACE_M,
    rules: IndicationRules | None = None,
) -> UtOutputs:
    """Gate the A-scans, paint the maps, find the indications.

    Raises:
        NdtError: An unknown material or a gate outside the A-scan window.
    """
    velocity = material(material_name).velocity_m_s if material_name is not None else None
    T = np.asarray(asc["T_base_tcp"], dtype=np.float64)
    readings, resolved = gate_scan(
        asc["samples"], float(asc["sample_rate_hz"]), cfg, gates=gates, velocity_m_s=velocity
    )
    layers = ut_cscans(
        readings,
        T[:, :3, 3],
        frame,
        cell_m=cell_m,
        origin_m=origin_m,
        shape=shape,
        x_axes_base=T[:, :3, 0],
        face_m=face_m,
    )
    grids = {lay.kind: lay.grid for lay in layers}
    ind, labels = find_indications(grids, frame, T[:, :3, 3], resolved, rules)
    name = None if material_name is None else material(material_name).name
    return UtOutputs(readings, resolved, name, layers, ind, labels)


def save_layer(
    d: Path,
    name: str,
    grid: CScanGrid,
    frame: SurfaceFrame,
    unit: str,
    *,
    scales: ScaleRanges | None = None,
    gates: dict[str, Any] | None = None,
) -> dict[str, Path]:
    """Write ``<name>.npz`` (image, count, grid, frame, unit, colour range, gates) and its PNG."""
    kind = name.removeprefix("cscan_")
    user = (scales or {}).get(kind)
    sc = scale_for(kind, vmin=user[0] if user else None, vmax=user[1] if user else None)
    npz = d / f"{name}.npz"
    extra: dict[str, Any] = {}
    if gates is not None:
        extra["gates"] = np.asarray(json.dumps(gates))
        extra["gain_db"] = np.asarray(gates["gain_db"])
    np.savez_compressed(
        npz,
        image=grid.image,
        count=grid.count,
        origin_m=grid.origin_m,
        cell_m=np.asarray(grid.cell_m),
        T_base_map=frame.T_base_map,
        unit=np.asarray(unit),
        display_range=np.asarray([sc.vmin, sc.vmax]),
        display_unit=np.asarray(sc.display_unit),
        **extra,
    )
    png = d / f"{name}.png"
    cv2.imwrite(str(png), render_layer(grid, sc))
    return {f"{name}.npz": npz, f"{name}.png": png}


def gates_document(out: UtOutputs, cfg: UtGateConfig | None = None) -> dict[str, Any]:
    """``gates.json``: the resolved gate set, material and velocity, probe delay line."""
    c = cfg or UtGateConfig()
    doc = out.gates.to_dict()
    doc["material"] = out.material
    doc["velocity_m_s"] = material(out.material).velocity_m_s if out.material else None
    doc["delay_path_m"] = c.delay_path_m
    doc["couplant_velocity_m_s"] = c.couplant_velocity_m_s
    return doc


def write_ut_outputs(
    d: Path,
    out: UtOutputs,
    frame: SurfaceFrame,
    *,
    scales: ScaleRanges | None = None,
    rules: IndicationRules | None = None,
    cfg: UtGateConfig | None = None,
) -> dict[str, Path]:
    """Write the maps, ``gates.json`` and ``indications.json`` into ``d``; name → path."""
    files: dict[str, Path] = {}
    doc = gates_document(out, cfg)
    stale = d / "cscan_thickness.npz"
    if not any(lay.kind == "thickness" for lay in out.layers) and stale.exists():
        stale.unlink()  # a regate without a material must not leave the old thickness map
        (d / "cscan_thickness.png").unlink(missing_ok=True)
    for layer in out.layers:
        files.update(
            save_layer(
                d, f"cscan_{layer.kind}", layer.grid, frame, layer.unit, scales=scales, gates=doc
            )
        )
    (d / "gates.json").write_text(json.dumps(doc, indent=2))
    files["gates.json"] = d / "gates.json"
    ind = {
        "frame": "base",
        "T_base_map": frame.T_base_map.tolist(),
        "rules": (rules or IndicationRules()).to_dict(),
        "gates": doc,
        "indications": out.indications,
    }
    (d / "indications.json").write_text(json.dumps(ind, indent=2))
    files["indications.json"] = d / "indications.json"
    return files


def ut_summary(uo: UtOutputs) -> dict[str, Any]:
    """The ``ut`` block of summary.json: gain, material, indication count, median thickness."""
    th = uo.readings.thickness_m[np.isfinite(uo.readings.thickness_m)]
    return {
        "gain_db": uo.gates.gain_db,
        "reference": uo.gates.reference,
        "material": uo.material,
        "thickness_median_m": float(np.median(th)) if th.size else None,
        "indications": len(uo.indications),
    }
