"""The part of a plan the scan controller executes (see docs/scan-format.md).

Accepted: the planner's ``plan.json`` version 2 (docs/plan-format.md; validated with
:class:`backend.planning.document.PlanDocument`; its approach, transfers and in-contact
steps are executed as planned), or — plans of other sources and version 1 — any mapping with
``waypoints`` as a list of ``{"p": [x, y, z], "n": [nx, ny, nz], "segment": k}`` (or
arrays ``p``/``n``/``segment``), optional ``tool_poses`` (N, 4, 4), ``joint_path`` (N, 6)
and ``approach`` (``{"joint_path" | "path": [[6 angles], ...]}`` or a list of
configurations; a final configuration equal to ``joint_path[0]`` is dropped).
Everything is in the robot base frame of the station, metres, outward normals.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import PlanFormatError

F64 = NDArray[np.float64]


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


def _array(value: Any, shape_tail: tuple[int, ...], name: str) -> F64:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise PlanFormatError(f"{name} must be numbers", field=name) from None
    if a.ndim != 1 + len(shape_tail) or a.shape[1:] != shape_tail or not np.all(np.isfinite(a)):
        raise PlanFormatError(
            f"{name} must be finite with shape (N, {', '.join(map(str, shape_tail))}), "
            f"got {a.shape}",
            field=name,
        )
    return a


def _from_v2(data: dict[str, Any]) -> ScanPlan:
    from pydantic import ValidationError

    from backend.planning.document import PlanDocument

    try:
        doc = PlanDocument.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(x) for x in err["loc"]) or "plan"
        raise PlanFormatError(f"plan.json {where}: {err['msg']}", field=where) from None
    P = np.array([w.p for w in doc.waypoints], dtype=np.float64)
    N = np.array([w.n for w in doc.waypoints], dtype=np.float64)
    norms = np.linalg.norm(N, axis=1)
    if np.any(norms < 1e-9):
        raise PlanFormatError("waypoint normals must be non-zero", field="waypoints.n")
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
        normals_base=N / norms[:, None],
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


def plan_from_dict(data: dict[str, Any]) -> ScanPlan:
    """Parse a plan mapping (see the module docstring).

    Raises:
        PlanFormatError: Missing or malformed fields.
    """
    from backend.planning.document import is_plan_v2

    if is_plan_v2(data):
        return _from_v2(data)
    if not isinstance(data, dict) or "waypoints" not in data:
        raise PlanFormatError("a plan needs 'waypoints'", field="waypoints")
    wp = data["waypoints"]
    if isinstance(wp, dict):
        p, n = wp.get("p"), wp.get("n")
        seg = wp.get("segment", np.zeros(len(p or [])))
    elif isinstance(wp, list) and all(isinstance(w, dict) for w in wp):
        try:
            p = [w["p"] for w in wp]
            n = [w["n"] for w in wp]
        except KeyError as exc:
            raise PlanFormatError(
                f"every waypoint needs {exc.args[0]!r}", field="waypoints"
            ) from None
        seg = [w.get("segment", 0) for w in wp]
    else:
        raise PlanFormatError(
            "waypoints must be a list of {p, n, segment} or arrays", field="waypoints"
        )
    P = _array(p, (3,), "waypoints.p")
    N = _array(n, (3,), "waypoints.n")
    if len(P) == 0 or len(N) != len(P):
        raise PlanFormatError(
            f"waypoints need as many normals as points and at least one, got {len(P)} and {len(N)}",
            field="waypoints",
        )
    norms = np.linalg.norm(N, axis=1)
    if np.any(norms < 1e-9):
        raise PlanFormatError("waypoint normals must be non-zero", field="waypoints.n")
    N = N / norms[:, None]
    S = np.asarray(seg, dtype=np.int64).reshape(-1)
    if len(S) != len(P):
        raise PlanFormatError(
            "waypoints.segment must have one entry per waypoint", field="waypoints"
        )
    tool = data.get("tool_poses")
    T = None if tool is None else _array(tool, (4, 4), "tool_poses")
    if T is not None and len(T) != len(P):
        raise PlanFormatError(
            f"tool_poses has {len(T)} poses for {len(P)} waypoints", field="tool_poses"
        )
    jp = data.get("joint_path")
    Q = None if jp is None or len(jp) == 0 else _array(jp, (6,), "joint_path")
    ap = data.get("approach")
    if isinstance(ap, dict):
        # Our fixtures write "joint_path", the planner's plan.json "path".
        ap = ap.get("joint_path", ap.get("path", []))
    A = np.zeros((0, 6)) if ap is None or len(ap) == 0 else _array(ap, (6,), "approach")
    if Q is not None and len(A) > 1 and np.allclose(A[-1], Q[0], atol=1e-6):
        # The planner's approach ends at the start configuration *on* the surface; the
        # controller goes to a standoff above it and couples along the normal instead.
        A = A[:-1]
    return ScanPlan(P, N, S, T, Q, A)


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
