"""The ``plan`` job kind: a stored capture + an ROI → a ``plan.json`` artifact and a plan row.

The capture is named by its id only; the local CLI (``hullscan plan --capture DIR``) is what
plans from a directory, in the operator's own process.
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from .context import JobContext
from .references import RowId, ToolName
from .registry import job_kind

if TYPE_CHECKING:
    from backend.planning import CellDescription


class PlanOptions(BaseModel):
    model_config = ConfigDict(extra="forbid")

    strategy: Literal["closest", "longest", "shortest"] = "longest"
    direction: Literal["rows", "cols"] = "rows"
    spacing_m: float = Field(0.020, gt=0.0, le=0.5, description="Largest line spacing [m].")
    step_m: float = Field(0.010, gt=0.0, le=0.5, description="Largest waypoint step [m].")
    tool: ToolName = "cw_probe"
    margin_m: float = Field(0.01, ge=0.0, le=0.2)
    jump_threshold_rad: float = Field(0.5, gt=0.0, le=6.3)
    locate: Literal["large", "none"] = "large"
    standoff_m: float = Field(
        0.02, gt=0.0, le=0.5, description="Approach end and transfer lift above the surface [m]."
    )
    seed: int = 0


class PlanParams(BaseModel):
    # Unknown params are refused, so a client still sending ``capture_dir`` learns it is gone.
    model_config = ConfigDict(extra="forbid")

    capture_id: RowId = Field(description="Id of a stored capture.")
    roi: dict[str, Any] = Field(description='roi.json content: {"polygons": [[[u, v], ...]]}.')
    options: PlanOptions = Field(default_factory=PlanOptions)
    cell: dict[str, Any] | None = Field(
        None,
        description="cell.yaml content (docs/collision.md): mounting plane and floor [m], "
        "unseen-space policy, free zones and fixtures in the base frame [m, rad]; "
        "None: no fixtures, unseen space free.",
    )

    @field_validator("cell")
    @classmethod
    def _valid_cell(cls, v: dict[str, Any] | None) -> dict[str, Any] | None:
        if v is not None:
            from backend.planning import PlanInputError, parse_cell

            try:
                parse_cell(v, source="cell")
            except PlanInputError as exc:
                raise ValueError(exc.message) from None
        return v

    def cell_description(self) -> CellDescription | None:
        """The validated cell description, or None."""
        if self.cell is None:
            return None
        from backend.planning import parse_cell

        return parse_cell(self.cell)


@job_kind("plan", params=PlanParams)
def plan_job(ctx: JobContext, params: PlanParams) -> dict[str, Any]:
    """Plan a collision-checked raster scan of an ROI of a capture and store plan.json."""
    from backend.db import crud
    from backend.perception import parse_roi
    from backend.planning import make_plan

    from .capture_io import load_capture

    roi = parse_roi(params.roi)
    ctx.report(0.02, stage="loading capture")
    with ctx.session_factory() as session:
        capture = load_capture(session, ctx.store, capture_id=params.capture_id)
    ctx.check_cancelled()

    def progress(fraction: float, stage: str) -> None:
        ctx.report(0.05 + 0.85 * fraction, stage=stage)
        ctx.check_cancelled()

    plan = make_plan(
        capture,
        roi,
        progress=progress,
        cell=params.cell_description(),
        **params.options.model_dump(),
    )
    doc = plan.to_dict()
    data = json.dumps(doc).encode()
    ctx.report(0.92, stage="storing")
    info = ctx.store.put_bytes(data)
    result: dict[str, Any] = {
        "plan_digest": info.digest,
        "n_waypoints": doc["meta"]["n_waypoints"],
        "n_rejected": doc["meta"]["n_rejected"],
        "rejection_breakdown": doc["meta"]["rejection_breakdown"],
        "planned_fraction": doc["meta"]["planned_fraction"],
        "n_transfers": doc["meta"]["n_transfers"],
        "approach_found": plan.approach is not None,
        "approach_error": doc["meta"]["approach_error"],
        "estimated_duration_s": doc["meta"]["estimated_duration_s"]["total_s"],
        "strategy": doc["strategy"],
        "timings_ms": doc["timings_ms"],
    }
    with ctx.session_factory() as session:
        crud.register_artifact(
            session, info=info, media_type="application/json", original_name="plan.json"
        )
        n_raster = max(int(doc["meta"]["n_raster_waypoints"]), 1)
        row = crud.create_plan(
            session,
            capture_id=params.capture_id,
            plan_digest=info.digest,
            params=params.model_dump(),
            n_waypoints=int(doc["meta"]["n_waypoints"]),
            n_lines=int(doc["meta"]["n_lines"]),
            reachable_fraction=doc["meta"]["n_waypoints"] / n_raster,
            estimated_duration_s=doc["meta"]["estimated_duration_s"]["total_s"],
            summary={
                "timings_ms": doc["timings_ms"],
                "n_rejected": doc["meta"]["n_rejected"],
                "planned_fraction": doc["meta"]["planned_fraction"],
                "approach_error": doc["meta"]["approach_error"],
                "estimated_duration_s": doc["meta"]["estimated_duration_s"],
            },
            job_id=ctx.job_id,
        )
        result["plan_id"] = row.id
        session.commit()
    return result
