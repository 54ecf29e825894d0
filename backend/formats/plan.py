"""The ``plan.json`` document models (docs/plan-format.md).

:class:`PlanDocument` is version 2, what the planner writes (``backend.planning.Plan``) and
the scan executor reads. :class:`WaypointPlanDocument` is the minimal waypoint plan other
sources give (version 1: the simulator's ground-truth fixtures, hand-made plans): waypoints
with outward normals, optionally tool poses, joint path and an approach; the executor
plans its own standoff and lifts for it. No algorithm imports here; the JSON Schemas in
``docs/schemas/`` are generated from these models (``python -m backend.formats``).
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from ._document import Document

Vec3 = tuple[float, float, float]
Q6 = tuple[float, float, float, float, float, float]
Row4 = tuple[float, float, float, float]
Mat4 = tuple[Row4, Row4, Row4, Row4]
PLAN_FORMAT = "hullscan.plan"
PLAN_VERSION = 2


class WaypointDoc(Document):
    """A kept waypoint: raster index, point and outward normal (base frame)."""

    index: int = Field(ge=0, description="Raster waypoint index (what `rejected` refers to).")
    p: Vec3
    n: Vec3 = Field(description="Outward unit surface normal (toward the camera).")
    segment: int = Field(ge=0, description="Contact sweep the waypoint belongs to.")
    line: int = Field(ge=0, description="Raster line.")
    interpolated: bool = Field(description="On a padded (interpolated) line.")
    pixel: tuple[float, float] = Field(description="(u, v) on the capture's image [px].")
    chain: int = Field(0, ge=0, description="Alg. 3 chain the waypoint belongs to.")


class ApproachDoc(Document):
    """The joint path from the capture configuration to the standoff above waypoint 0."""

    path: list[Q6] = Field(min_length=2)
    times: list[float] = Field(min_length=2, description="Arrival times [s], rest at each.")
    used_rrt: bool
    duration_s: float = Field(ge=0)
    length_rad: float = Field(ge=0)
    checked_resolution_rad: float = Field(gt=0)
    standoff_m: float = Field(gt=0, description="tcp back along tool z from waypoint 0 [m].")


class TransferDoc(Document):
    """Lift at waypoint ``before − 1``, the joint path, descend onto waypoint ``before``."""

    before: int = Field(ge=1)
    kind: Literal["line", "reconfiguration"]
    standoff_m: float = Field(gt=0)
    path: list[Q6] = Field(min_length=2)
    times: list[float] = Field(min_length=2)
    used_rrt: bool
    duration_s: float = Field(ge=0)


class ChainDoc(Document):
    first: int = Field(ge=0)
    count: int = Field(ge=1)
    branch: int = Field(ge=0, le=7)
    gen_count: int = Field(ge=1)
    cost: float = Field(ge=0)


class CandidateDoc(Document):
    q: Q6
    branch: int = Field(ge=0, le=7)
    gen_count: int = Field(ge=1)
    cost: float = Field(ge=0)


class RejectionDoc(Document):
    index: int = Field(ge=0)
    p: Vec3
    segment: int = Field(ge=0)
    reason: Literal["unreachable", "collision", "no_transfer"]
    detail: str


class PlanDocument(Document):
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


def is_plan_v2(doc: Any) -> bool:
    """True when ``doc`` (a parsed JSON value) claims to be a version-2 planner plan."""
    return (
        isinstance(doc, dict)
        and doc.get("format") == PLAN_FORMAT
        and doc.get("version") == PLAN_VERSION
    )


WAYPOINT_PLAN_FORMAT = "hullscan.plan/1"


class WaypointV1Doc(Document):
    """A waypoint of a version-1 plan: surface point, outward normal, raster segment
    (other keys are kept)."""

    model_config = ConfigDict(extra="allow", frozen=True, allow_inf_nan=False)

    p: Vec3 = Field(description="Point on the surface, base frame [m].")
    n: Vec3 = Field(description="Outward surface normal (need not be unit, must be non-zero).")
    segment: int = Field(0, ge=0, description="Raster segment (a new one may lift).")


class ApproachPathV1Doc(BaseModel):
    """A version-1 approach: the joint path from the current configuration to the start."""

    model_config = ConfigDict(extra="allow", frozen=True, allow_inf_nan=False)

    joint_path: list[Q6] | None = None
    path: list[Q6] | None = None

    @property
    def configurations(self) -> list[Q6]:
        """The path's configurations [rad] ("joint_path" or, as the planner names it, "path")."""
        return self.joint_path if self.joint_path is not None else (self.path or [])


class WaypointPlanDocument(BaseModel):
    """A version-1 plan (docs/scan-format.md, "Plan input"): the simulator's ground-truth
    fixtures (``"hullscan.plan/1"``), the planner's first format (``"hullscan.plan"``,
    version 1) and hand-made waypoint plans; other keys are kept.

    ``waypoints`` may also be given column-wise, ``{"p": [...], "n": [...], "segment":
    [...]}``; :meth:`from_columns` reads that form.
    """

    model_config = ConfigDict(extra="allow", frozen=True, allow_inf_nan=False)

    format: Literal["hullscan.plan/1", "hullscan.plan"] | None = None
    version: Literal[1] | None = None
    frame: Literal["base"] = "base"
    waypoints: list[WaypointV1Doc] = Field(min_length=1)
    tool_poses: list[Mat4] | None = None
    joint_path: list[Q6] | None = None
    approach: ApproachPathV1Doc | list[Q6] | None = None

    @model_validator(mode="before")
    @classmethod
    def from_columns(cls, data: Any) -> Any:
        """Turn column-wise waypoints into the list form."""
        if isinstance(data, dict) and isinstance(data.get("waypoints"), dict):
            cols = data["waypoints"]
            p, n = cols.get("p") or [], cols.get("n") or []
            seg = cols.get("segment")
            seg = [0] * len(p) if seg is None else list(seg)
            if not (len(p) == len(n) == len(seg)):
                raise ValueError(
                    f"waypoints need as many normals and segments as points, got {len(p)} "
                    f"points, {len(n)} normals and {len(seg)} segments"
                )
            rows = [{"p": a, "n": b, "segment": s} for a, b, s in zip(p, n, seg, strict=True)]
            data = {**data, "waypoints": rows}
        return data

    @model_validator(mode="after")
    def _consistent(self) -> WaypointPlanDocument:
        k = len(self.waypoints)
        for name, rows in (("tool_poses", self.tool_poses), ("joint_path", self.joint_path)):
            if rows is not None and len(rows) not in (0, k):
                raise ValueError(f"{name} has {len(rows)} entries for {k} waypoints")
        if any(sum(c * c for c in w.n) < 1e-18 for w in self.waypoints):
            raise ValueError("waypoint normals must be non-zero")
        return self

    @property
    def approach_path(self) -> list[Q6]:
        """The approach's configurations [rad], empty without one."""
        if self.approach is None:
            return []
        if isinstance(self.approach, ApproachPathV1Doc):
            return self.approach.configurations
        return self.approach
