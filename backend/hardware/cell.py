"""The cell boundary: what job kinds, routes and the viewer need from a cell.

A :class:`CellProvider` names the cell's scenes, draws their static geometry, takes RGB-D
captures and builds the stations a scan, a tap scan or a surface discovery runs in. The
service picks one by the setting ``cell`` (``HULLSCAN_CELL``); only the wiring (the CLI, the
app factory and the worker processes' start-up) constructs it. Everything crossing the
boundary is project data: names, numbers, numpy arrays, paths, the hardware Protocols of
:mod:`._protocols` and the result types of the backend stages.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol

import numpy as np
from numpy.typing import NDArray

from backend.core.errors import HullscanError

from ._protocols import LaserArray, Robot, UltrasonicProbe

F64 = NDArray[np.float64]
CaptureErrorModel = Literal["exact", "realistic"]
"""Calibration errors of a simulated camera (docs/capture-format.md); a real cell has its own."""


class CellUnavailableError(HullscanError):
    """The configured cell cannot be provided by this build (e.g. ``HULLSCAN_CELL=ur``)."""


class UnknownSceneError(HullscanError):
    """A scene name that is not one of the cell's scenes."""


@dataclass(frozen=True)
class SceneInfo:
    """A scene of the cell.

    Attributes:
        name: Its name (what job params give).
        part: Kind of part it holds (``"flat_plate"``, ``"hull_section"`` ...).
        stations: Number of robot stations.
    """

    name: str
    part: str
    stations: int


@dataclass(frozen=True)
class SceneMesh:
    """A named triangle mesh in a station's robot base frame.

    Attributes:
        name: Name of the body (``"part"``, ``"floor"`` ...).
        vertices: (N, 3) vertex positions [m].
        faces: (M, 3) vertex indices.
    """

    name: str
    vertices: F64
    faces: NDArray[np.int64]


@dataclass(frozen=True)
class SceneGeometry:
    """What the viewer draws of a scene at one station (robot base frame, [m]).

    Attributes:
        part: The part's surface mesh.
        obstacles: Every other body of the cell (floor, fixtures ...).
    """

    part: SceneMesh
    obstacles: list[SceneMesh] = field(default_factory=list)


class ScanStation(Protocol):
    """A built station for a contact scan: the arm, the lasers and the UT probe."""

    @property
    def robot(self) -> Robot: ...

    @property
    def lasers(self) -> LaserArray: ...

    @property
    def probe(self) -> UltrasonicProbe: ...

    @property
    def material(self) -> str:
        """Name of the part's material (its UT velocity is looked up from it)."""
        ...

    def restore_robot(self, q: F64, *, force_n: float = 0.0) -> None:
        """Put the arm at rest at ``q`` (6,) [rad], pressing with ``force_n`` [N] if in contact."""
        ...


class CsfaStation(Protocol):
    """A built station for surface discovery (thesis ch. 3) with the tool's lasers."""

    @property
    def robot(self) -> Robot: ...

    def run(self, start_point: Sequence[float], *, config: Any, on_progress: Any) -> Any:
        """Run the discovery from ``start_point`` (base frame [m]).

        Args:
            start_point: First surface point (3,) [m].
            config: A ``backend.csfa.CsfaConfig``.
            on_progress: ``(n_points, n_open, t_s) -> None``, or None.

        Returns:
            The ``backend.csfa.CsfaResult``.
        """
        ...

    def write_truth(self, out: Path) -> None:
        """Write ``truth/part_base.ply`` (the reference surface) under ``out``."""
        ...

    def truth_errors(self, p: F64, n: F64) -> dict[str, Any]:
        """Distances [m] of points (N, 3) to the reference surface and normal errors [deg]."""
        ...


class TapOutcome(Protocol):
    """An executed tap scan: what was recorded and the files written."""

    @property
    def result(self) -> Any:
        """The ``backend.control.TapScanResult``."""
        ...

    @property
    def files(self) -> dict[str, Path]: ...

    @property
    def summary(self) -> dict[str, Any]: ...


class CellProvider(Protocol):
    """A cell the service drives: its scenes, captures and the stations scans run in.

    Every method names a scene by :meth:`scenes`'s names; an unknown name raises
    :class:`UnknownSceneError` (a name never becomes a path).
    """

    def scenes(self) -> list[str]:
        """Names of the cell's scenes, sorted."""
        ...

    def scene_info(self, scene: str) -> SceneInfo:
        """The scene ``scene``."""
        ...

    def geometry(self, scene: str, station: int) -> SceneGeometry:
        """The static part and obstacle meshes at ``station``, in its base frame."""
        ...

    def capture(
        self,
        scene: str,
        station: int,
        *,
        look_at: F64 | None = None,
        distance: float | None = None,
        seed: int = 0,
        errors: CaptureErrorModel = "exact",
        marker: str | None = None,
        match_stations: Sequence[int] = (),
    ) -> dict[str, bytes]:
        """Take an RGB-D capture; the capture directory's files (docs/capture-format.md).

        Args:
            scene: Scene name.
            station: Station index.
            look_at: Point (3,) [m] the camera aims at, or None for the part's centre.
            distance: Camera to ``look_at`` [m], or None for the default.
            seed: Seed of the sensor noise.
            errors: Calibration error model of the camera.
            marker: Image this code (payload) face-on instead (``look_at`` is then None).
            match_stations: With ``marker``: other stations whose reach the view must share.
        """
        ...

    def scan_station(
        self,
        scene: str,
        station: int,
        *,
        q0: F64,
        seed: int = 0,
        blocked_lasers: Sequence[int] = (),
        force_spike: tuple[float, float, float] | None = None,
    ) -> ScanStation:
        """Build the station for a contact scan with the arm at ``q0`` (6,) [rad].

        ``blocked_lasers`` and ``force_spike`` ``(t_start_s, duration_s, extra_n)`` are
        injected faults (demonstrations and tests); a real cell refuses them.
        """
        ...

    def csfa_station(
        self, scene: str, station: int, *, start_point: Sequence[float], seed: int = 0
    ) -> CsfaStation:
        """Build the station for surface discovery, the arm facing ``start_point`` [m]."""
        ...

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
    ) -> TapOutcome:
        """Tap every waypoint of a tap plan (its plan.json ``plan_doc``) and write the maps.

        Args:
            scene: Scene name.
            station: Station index.
            plan_doc: The stored plan document.
            out: Directory the maps and telemetry are written to.
            seed: Seed of the sensor noise.
            on_progress: ``(i, n, stage) -> None`` per waypoint.
            on_state: ``(RobotState, force_n) -> None`` per control period.
            check: Called between units of work; raises to stop.
        """
        ...


CellName = Literal["sim", "ur"]
"""The cells a setting may choose."""


def unavailable_cell(name: str) -> CellUnavailableError:
    """The start-up error for a cell this build cannot provide."""
    if name == "ur":
        return CellUnavailableError(
            "HULLSCAN_CELL=ur: the real UR10e cell provider is not available in this build yet "
            "(docs/development.md, 'The cell boundary'); use HULLSCAN_CELL=sim"
        )
    return CellUnavailableError(f"HULLSCAN_CELL={name!r}: unknown cell; choose sim or ur")
