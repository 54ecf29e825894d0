"""What an executor runs for a plan document: its motions, and the states along them.

:func:`motions` reads a ``plan.json`` dict (versions 1 and 2, docs/plan-format.md) into
:class:`Motions`: the configuration and tool pose of every waypoint, which steps are
slid in contact, the transfers (lift along tool z, joint path, descent) and the
approach. :func:`interpolate` samples a joint path at a joint resolution and
:func:`tool_line` follows a straight tcp move along tool z as a Cartesian executor
does; :mod:`sim.plan_eval` checks what they give against the true scene.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from backend.core.arrays import F64, Bool
from backend.formats import ApproachPathV1Doc, PlanDocument, WaypointPlanDocument, is_plan_v2
from backend.robot import UR10E, RobotDescription, fk, ik_tcp, load_tool_calibration

from .configuration_check import sample_joint_path

V1_LIFT_GAP_M = 0.03
"""Version-1 executors slide between segments closer than this, else lift (ScanConfig)."""
V1_STANDOFF_M = 0.02
"""Version-1 executors lift this far along tool z for a transfer [m] (ScanConfig)."""
MATCH_RAD = 1e-3
"""Joint distance [rad] above which a motion does not start where the previous ended."""


@dataclass(frozen=True)
class Transfer:
    """A lift–move–descend between waypoints ``before − 1`` and ``before``.

    Attributes:
        before: Index of the waypoint it leads to.
        standoff_m: Lift height along tool z [m].
        path: (P, 6) joint path from above ``before − 1`` to above ``before``, or None
            (version 1: the executor's joint move between the two standoff
            configurations, computed here).
        kind: ``line`` / ``reconfiguration`` (version 2) or ``segment`` (version 1).
    """

    before: int
    standoff_m: float
    path: F64 | None
    kind: str


@dataclass(frozen=True)
class Motions:
    """What an executor runs for a plan.

    Attributes:
        version: Plan format version.
        joint_path: (K, 6) configuration per waypoint [rad].
        tool_poses: (K, 4, 4) T_base_tcp per waypoint.
        contact: (K − 1,) True where step k → k + 1 is slid in contact.
        transfers: The transfers, in order.
        approach: (A, 6) joint path from the capture configuration to the standoff
            configuration, or None.
        approach_standoff_m: The approach's descent length along tool z [m].
        capture_q: (6,) the capture configuration [rad].
        margin_m: The plan's collision margin [m].
        standoff_m: The plan's standoff option [m].
    """

    version: int
    joint_path: F64
    tool_poses: F64
    contact: Bool
    transfers: tuple[Transfer, ...]
    approach: F64 | None
    approach_standoff_m: float
    capture_q: F64
    margin_m: float
    standoff_m: float


def motions(doc: dict[str, Any], capture_q: F64 | None = None) -> Motions:
    """The executor's motions of a ``plan.json`` document (version 1 or 2).

    Version 1 has no ``transfers``: between segments the executor slides when the next
    start is within :data:`V1_LIFT_GAP_M`, else lifts by :data:`V1_STANDOFF_M` and moves
    in joint space to the standoff configuration above the next start; its approach ends
    at ``joint_path[0]`` with the standoff configuration just before (the descent).

    Args:
        doc: The plan document.
        capture_q: The capture configuration when the document does not name it
            (version 1).
    """
    if is_plan_v2(doc):
        plan = PlanDocument.model_validate(doc)
        version, opts, meta = 2, plan.options, plan.meta
        Q = np.asarray(plan.joint_path, dtype=np.float64).reshape(-1, 6)
        T = np.asarray(plan.tool_poses, dtype=np.float64).reshape(-1, 4, 4)
        segments = [w.segment for w in plan.waypoints]
        A = None if plan.approach is None else np.asarray(plan.approach.path, dtype=np.float64)
        ap_standoff = None if plan.approach is None else plan.approach.standoff_m
    else:
        old = WaypointPlanDocument.model_validate(doc)
        version, extra = 1, old.model_extra or {}
        opts, meta = extra.get("options", {}), extra.get("meta", {})
        Q = np.asarray(old.joint_path or [], dtype=np.float64).reshape(-1, 6)
        T = np.asarray(old.tool_poses or [], dtype=np.float64).reshape(-1, 4, 4)
        segments = [w.segment for w in old.waypoints]
        path = old.approach_path
        A = np.asarray(path, dtype=np.float64).reshape(-1, 6) if path else None
        ap_extra = old.approach.model_extra if isinstance(old.approach, ApproachPathV1Doc) else {}
        ap_standoff = (ap_extra or {}).get("standoff_m")
    cq = meta.get("capture_joint_positions")
    if cq is None:
        cq = capture_q
    if cq is None:
        raise ValueError("the plan names no capture configuration and none was given")
    standoff = float(opts.get("standoff_m", 0.05))
    contact = np.ones(max(len(Q) - 1, 0), dtype=bool)
    transfers: list[Transfer] = []
    if version >= 2:
        for t in plan.transfers:
            contact[t.before - 1] = False
            path_t = np.asarray(t.path, dtype=np.float64).reshape(-1, 6)
            transfers.append(Transfer(t.before, t.standoff_m, path_t, t.kind))
    else:
        seg = np.array(segments)
        for k in (np.nonzero(np.diff(seg) != 0)[0] + 1).tolist():
            if np.linalg.norm(T[k, :3, 3] - T[k - 1, :3, 3]) > V1_LIFT_GAP_M:
                contact[k - 1] = False
                transfers.append(Transfer(k, V1_STANDOFF_M, None, "segment"))
    approach_standoff = standoff if ap_standoff is None else float(ap_standoff)
    if A is not None and version < 2 and len(A) >= 2 and np.abs(A[-1] - Q[0]).max() < MATCH_RAD:
        A = A[:-1]  # version 1 ends in contact; its last leg is the descent
    return Motions(
        version,
        Q,
        T,
        contact,
        tuple(sorted(transfers, key=lambda t: t.before)),
        A,
        approach_standoff,
        np.asarray(cq, dtype=np.float64),
        float(opts.get("margin_m", 0.01)),
        standoff,
    )


def interpolate(path: F64, resolution_rad: float) -> tuple[F64, NDArray[np.int64]]:
    """States (S, 6) along a joint polyline (P, 6), no joint moving more than
    ``resolution_rad`` between neighbours, both ends of every segment included; and the
    segment (S,) of each state (P = 1: the single state, segment 0)."""
    Q = np.asarray(path, dtype=np.float64).reshape(-1, 6)
    if len(Q) == 1:
        return Q.copy(), np.zeros(1, dtype=np.int64)
    S, seg, _ = sample_joint_path(Q, resolution_rad)
    return S, seg


def tool_line(
    q0: F64,
    T_from: F64,
    distance_m: float,
    *,
    tool: str = "cw_probe",
    robot: RobotDescription = UR10E,
    step_m: float = 0.001,
) -> tuple[F64, bool]:
    """Configurations of a straight tcp move along tool z, as a Cartesian executor runs it.

    The tcp moves from ``T_from`` by ``distance_m`` along its own z (negative: back,
    a lift), orientation fixed; IK every ``step_m`` on the branch nearest ``q0``, each
    joint unwrapped continuously from ``q0``.

    Returns:
        ``(states (n, 6), ok)``: ok is False when the branch leaves the workspace or
        jumps (a step above 0.05 rad at 1 mm: a singularity) on the way.
    """
    cal = load_tool_calibration(tool)
    n = max(2, int(np.ceil(abs(distance_m) / step_m)) + 1)
    s = np.linspace(0.0, float(distance_m), n)
    T = np.repeat(T_from[None], n, axis=0)
    T[:, :3, 3] = T_from[:3, 3] + s[:, None] * T_from[:3, 2]
    ik = ik_tcp(T, cal, robot=robot)
    d0 = np.abs(((ik.q[0] - q0 + np.pi) % (2 * np.pi)) - np.pi).max(axis=1)
    d0 = np.where(np.isfinite(d0), d0, np.inf)
    b = int(np.argmin(d0))
    Qb = ik.q[:, b]
    if not np.all(np.isfinite(Qb)):
        good = np.all(np.isfinite(Qb), axis=1)
        last = int(np.argmin(good)) if not good.all() else n
        return _unwrap(q0, Qb[: max(last, 1)]), False
    out = _unwrap(q0, Qb)
    jump = np.abs(np.diff(np.vstack([q0, out]), axis=0)).max()
    return out, bool(jump <= 0.05)


def _unwrap(q0: F64, Q: F64) -> F64:
    return np.asarray(np.unwrap(np.vstack([q0, Q]), axis=0)[1:])


def decimate(Q: F64, resolution_rad: float) -> F64:
    """A subsequence of dense states (first and last kept) with no joint moving more than
    ``resolution_rad`` between kept neighbours (the dense states are ≤ that apart)."""
    keep = [0]
    for i in range(1, len(Q)):
        if np.abs(Q[i] - Q[keep[-1]]).max() > resolution_rad:
            keep.append(i - 1 if i - 1 > keep[-1] else i)
    if keep[-1] != len(Q) - 1:
        keep.append(len(Q) - 1)
    return Q[keep]


def tcp_positions(Q: F64, tool: str = "cw_probe", robot: RobotDescription = UR10E) -> F64:
    """(N, 3) tcp positions of configurations (N, 6) [m, base frame]."""
    cal = load_tool_calibration(tool)
    return np.asarray((fk(Q, robot) @ cal.T_flange_tcp)[:, :3, 3])


__all__ = [
    "MATCH_RAD",
    "V1_LIFT_GAP_M",
    "V1_STANDOFF_M",
    "Motions",
    "Transfer",
    "decimate",
    "interpolate",
    "motions",
    "tcp_positions",
    "tool_line",
]
