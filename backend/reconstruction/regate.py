"""``regate``: remake a scan directory's UT maps from its stored A-scans with new gates.

Reads ``ascans.npz`` and the map grid of ``summary.json`` (``map``: cell, origin, shape,
``T_base_map``), gates the A-scans with the given gate set (missing gates resolve from
the data, as in the scan) and the part's material (default: the one ``gates.json``
recorded), and rewrites the ``cscan_*`` maps, ``gates.json``, ``indications.json``, the
UT layers of ``twin.ply``/``twin.glb`` and the ``ut`` block of ``summary.json``. Nothing
is rescanned; telemetry, friction maps and the mesh stay as they are.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from backend.ndt import GateSet

from .errors import ReconstructionError
from .hull_twin import load_twin
from .indications import IndicationRules
from .surface_map import SurfaceFrame
from .twin import colour_twin, grid_layers
from .ut_maps import PROBE_FACE_M, UtGateConfig
from .ut_outputs import ScaleRanges, UtOutputs, process_ut, ut_summary, write_ut_outputs

UT_KINDS = ("amplitude", "backwall", "tof", "thickness", "offset", "indication")


@dataclass
class RegateResult:
    """What :func:`regate_scan_dir` rewrote.

    Attributes:
        directory: The scan directory.
        outputs: Gates, maps and indications.
        files: Name → path of every file rewritten.
    """

    directory: Path
    outputs: UtOutputs
    files: dict[str, Path] = field(default_factory=dict)


def _read_json(path: Path) -> dict[str, Any]:
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ReconstructionError(f"{path.name}: not a readable JSON file: {exc}") from exc
    if not isinstance(doc, dict):
        raise ReconstructionError(f"{path.name}: expected a JSON object")
    return doc


def regate_scan_dir(
    scan_dir: str | Path,
    *,
    gates: GateSet | None = None,
    material: str | None = None,
    scales: ScaleRanges | None = None,
    rules: IndicationRules | None = None,
    ut_config: UtGateConfig | None = None,
    probe_face_m: float = PROBE_FACE_M,
) -> RegateResult:
    """Remake the UT products of a scan directory (see the module docstring).

    Args:
        scan_dir: A directory ``write_scan_dir`` wrote.
        gates: New gate set; ``None``: the automatic gates.
        material: Part material; ``None``: the one recorded in ``gates.json``, if any.
        scales: User colour ranges by map kind (display units).
        rules: When the maps call indications.
        ut_config: Probe delay line and automatic-gate rules.
        probe_face_m: Probe face edge [m].

    Raises:
        ReconstructionError: No A-scans or map grid in the directory.
        NdtError: An unknown material or a gate outside the A-scan window.
    """
    d = Path(scan_dir)
    if not (d / "ascans.npz").is_file():
        raise ReconstructionError(f"{d} has no ascans.npz: only a scan with UT data can be regated")
    summary = _read_json(d / "summary.json") if (d / "summary.json").is_file() else {}
    geo = summary.get("map")
    if not isinstance(geo, dict) or not {"cell_m", "origin_m", "shape", "T_base_map"} <= set(geo):
        raise ReconstructionError(f"{d}/summary.json has no 'map' grid (cell_m, origin_m, shape)")
    if material is None and (d / "gates.json").is_file():
        material = _read_json(d / "gates.json").get("material")
    with np.load(d / "ascans.npz") as z:
        asc = {k: z[k] for k in ("samples", "T_base_tcp", "sample_rate_hz")}
    frame = SurfaceFrame(np.asarray(geo["T_base_map"], dtype=np.float64))
    shape = (int(geo["shape"][0]), int(geo["shape"][1]))
    uo = process_ut(
        asc,
        frame,
        origin_m=np.asarray(geo["origin_m"], dtype=np.float64),
        shape=shape,
        cell_m=float(geo["cell_m"]),
        gates=gates,
        material_name=material,
        cfg=ut_config,
        face_m=probe_face_m,
        rules=rules,
    )
    res = RegateResult(d, uo)
    res.files.update(write_ut_outputs(d, uo, frame, scales=scales, rules=rules, cfg=ut_config))
    if (d / "twin.ply").is_file():
        twin = load_twin(d / "twin.ply")
        for k in UT_KINDS:
            twin.layers.pop(k, None)
        grids = {lay.kind: lay.grid for lay in uo.layers}
        twin.layers.update(grid_layers(grids, frame, twin.mesh.vertices, uo.labels))
        twin.color_by = "amplitude"
        colour_twin(twin.mesh, twin.layers, twin.color_by)
        ply, glb = twin.export(d)
        res.files["twin.ply"], res.files["twin.glb"] = ply, glb
    summary["ut"] = ut_summary(uo) | {"regated": True}
    (d / "summary.json").write_text(json.dumps(summary, indent=2))
    res.files["summary.json"] = d / "summary.json"
    return res
