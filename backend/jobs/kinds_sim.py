"""The capture job kind (``sim.capture``) and the scenes job params may name.

The capture comes from the job's cell (``ctx.cell``, chosen by the setting ``cell``); the
scene names are the cell's own (:func:`~.context.process_cell`).

A scene is named by one of the cell's names only (the simulated cell's ``sim/scenes/*.yaml``):
a scene file names meshes and textures the worker opens, so a client-chosen file would let it
read any server file.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, Field, StringConstraints, model_validator

from .capture_io import save_capture_files
from .context import JobContext, process_cell
from .errors import JobError
from .references import RowId, enum_schema, registered
from .registry import job_kind

if TYPE_CHECKING:
    from backend.hardware import CellProvider, SceneInfo


def builtin_scene_names() -> list[str]:
    """The scenes of this process's cell, sorted."""
    return sorted(process_cell().scenes())


SceneName = Annotated[
    str,
    StringConstraints(min_length=1, max_length=128),
    registered("scene", builtin_scene_names),
    Field(
        description="A built-in scene (GET /api/v1/sim/scenes).",
        json_schema_extra=enum_schema(builtin_scene_names),
    ),
]
"""A scene by its built-in name; a path or an unknown name does not validate."""


def load_builtin_scene(name: str, cell: CellProvider | None = None) -> SceneInfo:
    """The scene ``name`` of ``cell`` (this process's cell when omitted), never ``Path(name)``.

    Raises:
        JobError: ``name`` is not one of the cell's scenes.
    """
    from backend.core.errors import HullscanError

    try:
        return (cell or process_cell()).scene_info(name)
    except HullscanError as exc:
        raise JobError(exc.message) from exc


class SimCaptureParams(BaseModel):
    # Unknown params are ignored (not forbidden) here: clients send extra keys that the
    # size and depth limits of POST /jobs are tested with (tests/security/test_bad_input.py).
    scene: SceneName
    station: int = Field(0, ge=0)
    look_at: list[float] | None = Field(None, min_length=3, max_length=3)
    distance: float | None = Field(None, gt=0.25, le=3.0)
    seed: int = 0
    part_id: RowId | None = None
    session_id: RowId | None = None
    station_id: RowId | None = Field(None, description="The session's station it belongs to.")
    marker: str | None = Field(
        None,
        min_length=1,
        max_length=512,
        description="Image this code (payload) face-on for stitching (distance default 0.5 m).",
    )
    match_stations: list[int] = Field(
        default_factory=list,
        max_length=64,
        description="With marker: the other stations that image this code; the shot takes a "
        "view every one of them reaches, so a mount calibration error cancels from the links.",
    )
    errors: Literal["exact", "realistic"] = Field(
        "exact",
        description="Calibration errors of the simulated camera (docs/capture-format.md).",
    )

    @model_validator(mode="after")
    def _marker_or_look_at(self) -> SimCaptureParams:
        if self.marker is not None and self.look_at is not None:
            raise ValueError("give marker or look_at, not both")
        if self.match_stations and self.marker is None:
            raise ValueError("match_stations needs marker")
        if any(s < 0 for s in self.match_stations):
            raise ValueError("match_stations are station indices (>= 0)")
        return self


@job_kind("sim.capture", params=SimCaptureParams)
def sim_capture(ctx: JobContext, params: SimCaptureParams) -> dict[str, Any]:
    """Take an RGB-D capture with the job's cell and store it as a capture."""
    ctx.report(0.05, stage="loading scene", message=params.scene)
    load_builtin_scene(params.scene, ctx.cell)
    ctx.report(0.2, stage="capturing", message=f"station {params.station}")
    files = ctx.cell.capture(
        params.scene,
        params.station,
        look_at=None if params.look_at is None else np.asarray(params.look_at, dtype=float),
        distance=params.distance,
        seed=params.seed,
        errors=params.errors,
        marker=params.marker,
        match_stations=params.match_stations,
    )
    ctx.check_cancelled()
    ctx.report(0.8, stage="storing")
    with ctx.session_factory() as session:
        row = save_capture_files(
            session,
            ctx.store,
            files,
            source="simulator",
            part_id=params.part_id,
            session_id=params.session_id,
            station_id=params.station_id,
        )
        session.commit()
        capture_id = row.id
    return {"capture_id": capture_id, "scene": params.scene, "station": params.station}
