"""The simulated cell behind the service's cell boundary (``HULLSCAN_CELL=sim``).

:class:`SimCellProvider` implements ``backend.hardware.CellProvider`` over the built-in scenes
(``sim/scenes/*.yaml``) with the simulator's own capture, cell, tap and CSFA runs. A scene is
named only by a built-in name, read from the file the listing found: a scene file names meshes
and textures the worker opens, so a client-chosen file would let it read any server file.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from backend.core.transforms import transform_points
from backend.hardware import (
    LaserArray,
    Robot,
    SceneGeometry,
    SceneInfo,
    SceneMesh,
    UltrasonicProbe,
    UnknownSceneError,
)

from .capture import CAPTURE_ERRORS, capture_marker, capture_station, write_capture
from .cell import SimCell, build_cell
from .csfa_run import csfa_cell, run_in_cell, truth_errors, write_truth
from .faults import Faults
from .scene import Scene, list_builtin_scenes, load_scene
from .tap_run import TapRun, run_tap_scan
from .world import build_world

F64 = NDArray[np.float64]
CAPTURE_FILES = ("rgb.png", "depth.png", "camera.json")
"""The files of a capture directory (docs/capture-format.md)."""


@dataclass(frozen=True)
class SimScanStation:
    """A simulated station for a contact scan (``ScanStation``)."""

    cell: SimCell

    @property
    def robot(self) -> Robot:
        return self.cell.robot

    @property
    def lasers(self) -> LaserArray:
        return self.cell.lasers

    @property
    def probe(self) -> UltrasonicProbe:
        return self.cell.probe

    @property
    def material(self) -> str:
        return str(self.cell.world.part.material.name)

    def restore_robot(self, q: F64, *, force_n: float = 0.0) -> None:
        self.cell.restore_robot(q, force_n=force_n)


@dataclass(frozen=True)
class SimCsfaStation:
    """A simulated station for surface discovery (``CsfaStation``)."""

    cell: SimCell

    @property
    def robot(self) -> Robot:
        return self.cell.robot

    def run(self, start_point: Sequence[float], *, config: Any, on_progress: Any) -> Any:
        return run_in_cell(self.cell, start_point, config=config, on_progress=on_progress)

    def write_truth(self, out: Path) -> None:
        write_truth(self.cell, out)

    def truth_errors(self, p: F64, n: F64) -> dict[str, Any]:
        return truth_errors(self.cell, p, n)


class SimCellProvider:
    """The MuJoCo-simulated UR10e cell over the built-in scenes."""

    def scenes(self) -> list[str]:
        return list_builtin_scenes()

    def _scene(self, name: str) -> Scene:
        root = Path(str(resources.files("sim") / "scenes"))
        files = {n: root / f"{n}.yaml" for n in self.scenes()}
        if name not in files:
            raise UnknownSceneError(
                f"unknown scene {name!r}; built-in scenes: {', '.join(files)}", field="scene"
            )
        return load_scene(files[name])

    def scene_info(self, scene: str) -> SceneInfo:
        sc = self._scene(scene)
        return SceneInfo(name=sc.name, part=sc.part.kind, stations=len(sc.stations))

    def geometry(self, scene: str, station: int) -> SceneGeometry:
        world = build_world(self._scene(scene))
        T_base_cell = world.T_base_cell(station)
        part = world.part_mesh_in_base(station)
        obstacles = [
            SceneMesh(
                name=o.name,
                vertices=transform_points(T_base_cell, np.asarray(o.mesh.vertices)),
                faces=np.asarray(o.mesh.faces, dtype=np.int64),
            )
            for o in world.obstacles
        ]
        return SceneGeometry(
            part=SceneMesh(
                name="part",
                vertices=np.asarray(part.vertices, dtype=np.float64),
                faces=np.asarray(part.faces, dtype=np.int64),
            ),
            obstacles=obstacles,
        )

    def capture(
        self,
        scene: str,
        station: int,
        *,
        look_at: F64 | None = None,
        distance: float | None = None,
        seed: int = 0,
        errors: str = "exact",
        marker: str | None = None,
        match_stations: Sequence[int] = (),
    ) -> dict[str, bytes]:
        sc = self._scene(scene)
        model = CAPTURE_ERRORS[errors]
        if marker is not None:
            capture = capture_marker(
                sc,
                station,
                marker,
                distance=0.5 if distance is None else distance,
                seed=seed,
                errors=model,
                match_stations=match_stations,
            )
        else:
            capture = capture_station(
                sc, station, look_at=look_at, distance=distance, seed=seed, errors=model
            )
        with tempfile.TemporaryDirectory() as tmp:
            write_capture(capture, Path(tmp))
            return {n: (Path(tmp) / n).read_bytes() for n in CAPTURE_FILES}

    def scan_station(
        self,
        scene: str,
        station: int,
        *,
        q0: F64,
        seed: int = 0,
        blocked_lasers: Sequence[int] = (),
        force_spike: tuple[float, float, float] | None = None,
    ) -> SimScanStation:
        faults = None
        if blocked_lasers or force_spike is not None:
            faults = Faults(tuple(blocked_lasers), force_spike)
        cell = build_cell(self._scene(scene), station, q0=q0, seed=seed, faults=faults)
        return SimScanStation(cell)

    def csfa_station(
        self, scene: str, station: int, *, start_point: Sequence[float], seed: int = 0
    ) -> SimCsfaStation:
        cell = csfa_cell(self._scene(scene), station, seed=seed, start_point=start_point)
        return SimCsfaStation(cell)

    def tap(
        self,
        scene: str,
        station: int,
        plan_doc: dict[str, Any],
        out: Path,
        *,
        seed: int = 0,
        on_progress: Callable[[int, int, str], None] | None = None,
        on_state: Callable[[Any, float], None] | None = None,
        check: Callable[[], None] | None = None,
    ) -> TapRun:
        return run_tap_scan(
            self._scene(scene),
            station,
            plan_doc,
            out,
            seed=seed,
            on_progress=on_progress,
            on_state=on_state,
            check=check,
        )
