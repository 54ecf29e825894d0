"""Job kinds that drive the simulated cell (``sim.capture``).

The simulator is imported inside the job so the service never needs it unless a
simulated capture is asked for; a real cell would register its own capture kind.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, Field, model_validator

from .capture_io import CAPTURE_MEDIA_TYPES, save_capture_files
from .context import JobContext
from .registry import job_kind


class SimCaptureParams(BaseModel):
    scene: str = Field(
        min_length=1, max_length=128, description="Built-in scene name or scene file path."
    )
    station: int = Field(0, ge=0)
    look_at: list[float] | None = Field(None, min_length=3, max_length=3)
    distance: float | None = Field(None, gt=0.25, le=3.0)
    seed: int = 0
    part_id: str | None = None
    session_id: str | None = None
    station_id: str | None = Field(None, description="The session's station it belongs to.")
    marker: str | None = Field(
        None,
        min_length=1,
        max_length=512,
        description="Image this code (payload) face-on for stitching (distance default 0.5 m).",
    )
    errors: Literal["exact", "realistic"] = Field(
        "exact",
        description="Calibration errors of the simulated camera (docs/capture-format.md).",
    )

    @model_validator(mode="after")
    def _marker_or_look_at(self) -> SimCaptureParams:
        if self.marker is not None and self.look_at is not None:
            raise ValueError("give marker or look_at, not both")
        return self


@job_kind("sim.capture", params=SimCaptureParams)
def sim_capture(ctx: JobContext, params: SimCaptureParams) -> dict[str, Any]:
    """Take an RGB-D capture in the simulated cell and store it as a capture."""
    from sim.capture import CAPTURE_ERRORS, capture_marker, capture_station, write_capture
    from sim.scene import load_scene

    ctx.report(0.05, stage="loading scene", message=params.scene)
    scene = load_scene(params.scene)
    ctx.report(0.2, stage="capturing", message=f"station {params.station}")
    errors = CAPTURE_ERRORS[params.errors]
    if params.marker is not None:
        capture = capture_marker(
            scene,
            params.station,
            params.marker,
            distance=0.5 if params.distance is None else params.distance,
            seed=params.seed,
            errors=errors,
        )
    else:
        capture = capture_station(
            scene,
            params.station,
            look_at=None if params.look_at is None else np.asarray(params.look_at, dtype=float),
            distance=params.distance,
            seed=params.seed,
            errors=errors,
        )
    ctx.check_cancelled()
    ctx.report(0.8, stage="storing")
    with tempfile.TemporaryDirectory() as tmp:
        write_capture(capture, Path(tmp))
        files = {n: (Path(tmp) / n).read_bytes() for n in CAPTURE_MEDIA_TYPES}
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
