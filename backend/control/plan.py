"""The part of a plan the scan controller executes (see docs/scan-format.md).

Accepted: the planner's ``plan.json`` (docs/plan-format.md) or any mapping with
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
    """

    points_base: F64
    normals_base: F64
    segment: NDArray[np.int64]
    tool_poses: F64 | None
    joint_path: F64 | None
    approach: F64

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


def plan_from_dict(data: dict[str, Any]) -> ScanPlan:
    """Parse a plan mapping (see the module docstring).

    Raises:
        PlanFormatError: Missing or malformed fields.
    """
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
