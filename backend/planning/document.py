"""The ``plan.json`` document model (docs/plan-format.md), version 2.

One pydantic model that every writer and reader of a planner plan goes through: the
planner's :meth:`backend.planning.Plan.to_dict` output validates against it, and the scan
executor reads version-2 plans with it. No algorithm imports here. The JSON Schema in
``docs/plan.schema.json`` is generated from :class:`PlanDocument`.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

Vec3 = tuple[float, float, float]
Q6 = tuple[float, float, float, float, float, float]
Row4 = tuple[float, float, float, float]
Mat4 = tuple[Row4, Row4, Row4, Row4]
PLAN_FORMAT = "hullscan.plan"
PLAN_VERSION = 2


class _Doc(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class WaypointDoc(_Doc):
    """A kept waypoint: raster index, point and outward normal (base frame)."""

    index: int = Field(ge=0, description="Raster waypoint index (what `rejected` refers to).")
    p: Vec3
    n: Vec3 = Field(description="Outward unit surface normal (toward the camera).")
    segment: int = Field(ge=0, description="Contact sweep the waypoint belongs to.")
    line: int = Field(ge=0, description="Raster line.")
    interpolated: bool = Field(description="On a padded (interpolated) line.")
    pixel: tuple[float, float] = Field(description="(u, v) on the capture's image [px].")
    chain: int = Field(0, ge=0, description="Alg. 3 chain the waypoint belongs to.")


class ApproachDoc(_Doc):
    """The joint path from the capture configuration to the standoff above waypoint 0."""

    path: list[Q6] = Field(min_length=2)
    times: list[float] = Field(min_length=2, description="Arrival times [s], rest at each.")
    used_rrt: bool
    duration_s: float = Field(ge=0)
    length_rad: float = Field(ge=0)
    checked_resolution_rad: float = Field(gt=0)
    standoff_m: float = Field(gt=0, description="tcp back along tool z from waypoint 0 [m].")


class TransferDoc(_Doc):
    """Lift at waypoint ``before − 1``, the joint path, descend onto waypoint ``before``."""

    before: int = Field(ge=1)
    kind: Literal["line", "reconfiguration"]
    standoff_m: float = Field(gt=0)
    path: list[Q6] = Field(min_length=2)
    times: list[float] = Field(min_length=2)
    used_rrt: bool
    duration_s: float = Field(ge=0)


class ChainDoc(_Doc):
    first: int = Field(ge=0)
    count: int = Field(ge=1)
    branch: int = Field(ge=0, le=7)
    gen_count: int = Field(ge=1)
    cost: float = Field(ge=0)


class CandidateDoc(_Doc):
    q: Q6
    branch: int = Field(ge=0, le=7)
    gen_count: int = Field(ge=1)
    cost: float = Field(ge=0)


class RejectionDoc(_Doc):
    index: int = Field(ge=0)
    p: Vec3
    segment: int = Field(ge=0)
    reason: Literal["unreachable", "collision", "no_transfer"]
    detail: str


class PlanDocument(_Doc):
    """``plan.json`` version 2 (docs/plan-format.md)."""

    format: Literal["hullscan.plan"]
    version: Literal[2]
    frame: Literal["base"]
    units: dict[str, str]
    options: dict[str, Any]
    meta: dict[str, Any]
    waypoints: list[WaypointDoc] = Field(min_length=1)
    tool_poses: list[Mat4]
    joint_path: list[Q6]
    approach: ApproachDoc | None
    chains: list[ChainDoc] = Field(min_length=1)
    transfers: list[TransferDoc]
    strategy: Literal["closest", "longest", "shortest"]
    chosen_candidate: int = Field(ge=0)
    candidates: list[CandidateDoc] = Field(min_length=1)
    rejected: list[RejectionDoc]
    timings_ms: dict[str, float]

    @model_validator(mode="after")
    def _consistent(self) -> PlanDocument:
        k = len(self.waypoints)
        if len(self.tool_poses) != k or len(self.joint_path) != k:
            raise ValueError(
                f"tool_poses ({len(self.tool_poses)}) and joint_path ({len(self.joint_path)}) "
                f"need one entry per waypoint ({k})"
            )
        before = [t.before for t in self.transfers]
        if any(b >= k for b in before) or before != sorted(set(before)):
            raise ValueError("transfers must lead to distinct waypoints, in order, after the first")
        if sum(c.count for c in self.chains) != k:
            raise ValueError("the chains must hold every waypoint once")
        if self.chosen_candidate >= len(self.candidates):
            raise ValueError("chosen_candidate must index candidates")
        for name, pts in (
            ("approach", self.approach),
            *((f"transfer {t.before}", t) for t in self.transfers),
        ):
            if pts is not None and len(pts.path) != len(pts.times):
                raise ValueError(f"{name}: path and times need the same length")
        return self

    @property
    def standoff_m(self) -> float | None:
        return None if self.approach is None else self.approach.standoff_m


def plan_schema() -> dict[str, Any]:
    """The JSON Schema of :class:`PlanDocument`."""
    return PlanDocument.model_json_schema()


def is_plan_v2(doc: Any) -> bool:
    """True when ``doc`` (a parsed JSON value) claims to be a version-2 planner plan."""
    return (
        isinstance(doc, dict)
        and doc.get("format") == PLAN_FORMAT
        and doc.get("version") == PLAN_VERSION
    )


def as_array(rows: list[Any]) -> np.ndarray:
    """A document list as a float64 array."""
    return np.asarray(rows, dtype=np.float64)
