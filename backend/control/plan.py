"""The part of a plan the scan controller executes (see docs/scan-format.md).

Accepted: the planner's ``plan.json`` version 2 (docs/plan-format.md; validated with
:class:`backend.formats.PlanDocument`; its approach, transfers and in-contact steps are
executed as planned), or — plans of other sources and version 1 — a
:class:`backend.formats.WaypointPlanDocument`: ``waypoints`` as a list of ``{"p": [x, y,
z], "n": [nx, ny, nz], "segment": k}`` (or arrays ``p``/``n``/``segment``), optional
``tool_poses`` (N, 4, 4), ``joint_path`` (N, 6) and ``approach`` (``{"joint_path" |
"path": [[6 angles], ...]}`` or a list of configurations; a final configuration equal to
``joint_path[0]`` is dropped).
Everything is in the robot base frame of the station, metres, outward normals.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ValidationError

from backend.core.arrays import F64
from backend.formats import PlanDocument, WaypointPlanDocument, first_error, is_plan_v2

from .errors import PlanFormatError

_Model = TypeVar("_Model", bound=BaseModel)


@dataclass(frozen=True)
class PlannedTransfer:
    """A transfer the planner checked (see :class:`backend.planning.transfers.Transfer`).

    Attributes:
        before: Waypoint it leads to (it starts at ``before − 1``).
        standoff_m: Lift and descent along the tool axis [m].
        path: (P, 6) joint path from the lifted to the standoff configuration [rad].
        times: (P,) arrival times [s].
    """

    before: int
    standoff_m: float
    path: F64
    times: F64


@dataclass(frozen=True)
class ScanPlan:
    """Waypoints of a contact scan.

    Attributes:
        points_base: Waypoints (N, 3) on the (estimated) surface [m].
        normals_base: Outward surface normals (N, 3).
        segment: Raster segment index (N,) of each waypoint.
        tool_poses: Planned T_base_tcp (N, 4, 4), or None.
        joint_path: Planned configurations (N, 6) [rad], or None.
        approach: Approach joint path (M, 6) [rad] from the current configuration to the
            start; may be empty.
        approach_times: (M,) arrival times [s] of a planned approach (stream it as
            timed), or None (joint moves between the vertices).
        standoff_m: Where a planned approach ends: the tcp this far back along tool z from
            waypoint 0 [m]; None when the executor picks its own standoff.
        transfers: The planned transfers by the waypoint they lead to; every other step
            is made in contact. None: the executor lifts where a segment starts farther
            than ``ScanConfig.lift_gap_m`` away.
        speed_scale: Fraction of the joint limits the planned timings use.
        meta: What the plan says about itself (scene, station, capture configuration).
    """

    points_base: F64
    normals_base: F64
    segment: NDArray[np.int64]
    tool_poses: F64 | None
    joint_path: F64 | None
    approach: F64
    approach_times: F64 | None = None
    standoff_m: float | None = None
    transfers: dict[int, PlannedTransfer] | None = None
    speed_scale: float = 0.5
    meta: dict[str, Any] | None = None

    @property
    def capture_configuration(self) -> F64 | None:
        """(6,) where the plan expects the robot to start [rad] (its approach's start)."""
        return None if len(self.approach) == 0 else np.asarray(self.approach[0])

    def __len__(self) -> int:
        return int(self.points_base.shape[0])

    def path_length_m(self) -> float:
        """Length [m] of the waypoint polyline."""
        if len(self) < 2:
            return 0.0
        return float(np.linalg.norm(np.diff(self.points_base, axis=0), axis=1).sum())


def _validated(model: type[_Model], data: Any) -> _Model:
    """``data`` validated by a document model; the first error as a PlanFormatError."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        where, msg = first_error(exc)
        raise PlanFormatError(
            f"plan.json {where}: {msg}" if where else f"plan.json: {msg}", field=where or "plan"
        ) from None


def _unit_normals(n: list[Any]) -> F64:
    N = np.asarray(n, dtype=np.float64).reshape(-1, 3)
    norms = np.linalg.norm(N, axis=1)
    if np.any(norms < 1e-9):
        raise PlanFormatError("waypoint normals must be non-zero", field="waypoints.n")
    return np.asarray(N / norms[:, None], dtype=np.float64)


def _from_v2(data: dict[str, Any]) -> ScanPlan:
    doc = _validated(PlanDocument, data)
    P = np.array([w.p for w in doc.waypoints], dtype=np.float64)
    ap = doc.approach
    transfers = {
        t.before: PlannedTransfer(
            t.before,
            t.standoff_m,
            np.asarray(t.path, dtype=np.float64),
            np.asarray(t.times, dtype=np.float64),
        )
        for t in doc.transfers
    }
    return ScanPlan(
        points_base=P,
        normals_base=_unit_normals([w.n for w in doc.waypoints]),
        segment=np.array([w.segment for w in doc.waypoints], dtype=np.int64),
        tool_poses=np.asarray(doc.tool_poses, dtype=np.float64),
        joint_path=np.asarray(doc.joint_path, dtype=np.float64),
        approach=np.zeros((0, 6)) if ap is None else np.asarray(ap.path, dtype=np.float64),
        approach_times=None if ap is None else np.asarray(ap.times, dtype=np.float64),
        standoff_m=None if ap is None else ap.standoff_m,
        transfers=transfers,
        speed_scale=float(doc.options.get("speed_scale", 0.5)),
        meta=dict(doc.meta),
    )


def _from_v1(data: Any) -> ScanPlan:
    doc = _validated(WaypointPlanDocument, data)
    P = np.array([w.p for w in doc.waypoints], dtype=np.float64)
    T = None if doc.tool_poses is None else np.asarray(doc.tool_poses, dtype=np.float64)
    Q = None if not doc.joint_path else np.asarray(doc.joint_path, dtype=np.float64)
    path = doc.approach_path
    A = np.asarray(path, dtype=np.float64).reshape(-1, 6) if path else np.zeros((0, 6))
    if Q is not None and len(A) > 1 and np.allclose(A[-1], Q[0], atol=1e-6):
        # A planner-style approach ends at the start configuration *on* the surface; the
        # controller goes to a standoff above it and couples along the normal instead.
        A = A[:-1]
    return ScanPlan(
        P,
        _unit_normals([w.n for w in doc.waypoints]),
        np.array([w.segment for w in doc.waypoints], dtype=np.int64),
        T,
        Q,
        A,
    )


def plan_from_dict(data: Any) -> ScanPlan:
    """Parse a plan document (see the module docstring): version 2 by
    :class:`backend.formats.PlanDocument`, anything else by
    :class:`backend.formats.WaypointPlanDocument`.

    Raises:
        PlanFormatError: Missing or malformed fields, naming the first one.
    """
    return _from_v2(data) if is_plan_v2(data) else _from_v1(data)


def load_plan(path: str | Path) -> ScanPlan:
    """Read a plan JSON file.

    Raises:
        PlanFormatError: Unreadable or malformed.
    """
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise PlanFormatError(f"cannot read plan {str(path)!r}: {exc}", field="plan") from None
    return plan_from_dict(data)


def start_configuration(
    plan: ScanPlan,
    *,
    scene: str | None = None,
    station: int | None = None,
    robot_q_min: F64 | None = None,
    robot_q_max: F64 | None = None,
) -> F64:
    """Where a workflow scan of ``plan`` starts (6,) [rad]: its approach's first
    configuration, which is where the capture was taken.

    Args:
        plan: The plan to execute.
        scene: The scene the scan runs in; must be the plan's when the plan names one.
        station: The station; must be the plan's when the plan names one.
        robot_q_min: Joint ranges the start must lie in (default: the UR10e's).
        robot_q_max: See ``robot_q_min``.

    Raises:
        PlanFormatError: the plan has no approach (say why when the planner said), was
            made for another scene or station, or starts outside the joint ranges.
    """
    from backend.robot import UR10E

    meta = plan.meta or {}
    for key, want in (("scene", scene), ("station", station)):
        have = meta.get(key)
        if want is not None and have is not None and have != want:
            raise PlanFormatError(
                f"the plan was made for {key} {have!r}, not {want!r}: plan from a capture of "
                f"this {key}",
                field=key,
            )
    if len(plan.approach) == 0:
        why = meta.get("approach_error")
        raise PlanFormatError(
            "the plan has no approach from the capture configuration"
            + (f" ({why})" if why else "")
            + "; it cannot be executed — re-plan (another region or start strategy)",
            field="approach",
        )
    q = np.asarray(plan.approach[0], dtype=np.float64)
    cap = meta.get("capture_joint_positions")
    if cap is not None and np.max(np.abs(np.asarray(cap, dtype=np.float64) - q)) > 1e-6:
        raise PlanFormatError(
            "the plan's approach does not start at its capture configuration", field="approach"
        )
    lo = UR10E.q_min if robot_q_min is None else robot_q_min
    hi = UR10E.q_max if robot_q_max is None else robot_q_max
    if np.any(q < lo - 1e-9) or np.any(q > hi + 1e-9):
        raise PlanFormatError(
            f"the plan starts outside the joint ranges: {np.round(q, 3).tolist()}",
            field="approach",
        )
    return q
