"""A tap scan of a plan in the simulated cell, its maps and indications, written to a directory.

What ``hullscan tap`` and the ``tap`` job run: the plan is checked for the tap tester
(:func:`backend.control.tap_scan.tap_plan_from_dict`), the cell is built with the tap tester at
the plan's capture configuration (no teleport: the scan starts with the planned approach),
:class:`backend.control.tap_scan.TapScanner` taps every waypoint, and
:func:`backend.ndt.tapmaps.tap_maps` / :func:`~backend.ndt.tapmaps.write_tap_outputs` write
``taps.npz``, ``indications.json``, the map PNGs and ``summary.json``;
:func:`backend.reconstruction.write_tap_layers` the maps as C-scan files
(``cscan_tap_<metric>.npz``) and the twin of the tapped region (``twin.ply`` / ``.glb``).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from backend.control import (
    TapConfig,
    TapScanner,
    TapScanResult,
    start_configuration,
    tap_plan_from_dict,
)
from backend.ndt import TapMapConfig, TapMaps, tap_maps, write_tap_outputs
from backend.reconstruction import ReconstructionError, tap_frame, write_tap_layers

from .cell import SimCell, build_cell
from .scene import Scene, load_scene


@dataclass
class TapRun:
    """One executed tap scan.

    Attributes:
        cell: The simulated cell (tap tester).
        result: What the executor recorded.
        maps: Metrics, maps and indications (None when fewer than 2 taps were made).
        files: Written files by name.
        summary: ``summary.json``'s content.
    """

    cell: SimCell
    result: TapScanResult
    maps: TapMaps | None
    files: dict[str, Path]
    summary: dict[str, Any]


def run_tap_scan(
    scene: Scene | str,
    station: int,
    plan_doc: dict[str, Any],
    out: str | Path,
    *,
    seed: int = 0,
    config: TapConfig | None = None,
    map_config: TapMapConfig | None = None,
    on_progress: Callable[[int, int, str], None] | None = None,
    on_state: Callable[[Any, float], None] | None = None,
    check: Callable[[], None] | None = None,
    twin: bool = True,
) -> TapRun:
    """Check the plan, tap it in the physics cell and write the maps to ``out``.

    ``twin``: also build and export the twin of the tapped region.

    Raises:
        PlanFormatError: The plan is not a tap plan, too fine, or for another scene/station
            (nothing is written).
    """
    plan = tap_plan_from_dict(plan_doc)
    sc = scene if isinstance(scene, Scene) else load_scene(str(scene))
    q0 = start_configuration(plan, scene=sc.name, station=station)
    cell = build_cell(sc, station, q0=q0, seed=seed, tool="tap_tester")
    assert cell.tapper is not None
    scanner = TapScanner(
        cell.robot,
        cell.lasers,
        cell.tapper,
        config=config,
        on_progress=on_progress,
        on_state=on_state,
        check=check,
    )
    result = scanner.run(plan)
    a = result.arrays()
    maps = None
    files: dict[str, Path] = {}
    extra: dict[str, Any] = {}
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    if len(result.taps) >= 2:
        maps = tap_maps(
            a["p"],
            -a["T_base_tcp"][:, :3, 2],
            a["force_n"],
            a["sound"],
            sample_rate_hz=a["sample_rate_hz"],
            config=map_config,
        )
        files = write_tap_outputs(
            maps,
            out_dir,
            extra={
                "waypoint": result.waypoint,
                "tap_time_s": result.tap_time_s,
                "hold_force_n": result.hold_force_n,
                "T_base_tcp": a["T_base_tcp"],
                "t_s": a["t_s"],
                "force_n": a["force_n"].astype(np.float32),
                "sound": a["sound"].astype(np.float32),
                "sample_rate_hz": np.array(a["sample_rate_hz"]),
            },
        )
        try:
            opts = plan_doc["options"]
            half = 0.5 * float(np.hypot(float(opts["spacing_m"]), float(opts["step_m"])))
            layer_files, twin_info = write_tap_layers(maps, out_dir, twin=twin, half_width_m=half)
            frame = tap_frame(maps)
        except ReconstructionError as exc:  # the taps span no surface patch (one line)
            extra["twin"] = {"error": exc.message}
        else:
            files.update(layer_files)
            first = next(iter(maps.grids.values()))
            extra["map"] = {
                "cell_m": maps.config.cell_m,
                "origin_m": [float(x) for x in maps.origin_m],
                "shape": list(first.shape),
                "T_base_map": frame.T_base_map.tolist(),
            }
            extra["window_m"] = maps.config.window_m
            if twin:
                extra["twin"] = twin_info
    summary = {
        "scene": sc.name,
        "station": station,
        "completed": result.completed,
        "stop_reason": result.stop_reason,
        "stop_message": result.stop_message,
        "n_waypoints": len(plan),
        "n_taps": len(result.taps),
        "sim_time_s": result.sim_time_s,
        "wall_time_s": result.wall_time_s,
        "time_per_tap_s": result.time_per_tap_s,
        "hold_force_median_n": float(np.median(result.hold_force_n)) if result.taps else None,
        "sample_rate_hz": a["sample_rate_hz"],
        "windows_s": None if maps is None else list(maps.windows_s),
        "pitch_m": None if maps is None else list(maps.pitch_m),
        "n_indications": 0 if maps is None else len(maps.indications),
        **extra,
    }
    files["summary.json"] = out_dir / "summary.json"
    files["summary.json"].write_text(json.dumps(summary, indent=1))
    return TapRun(cell, result, maps, files, summary)


__all__ = ["TapRun", "run_tap_scan"]
