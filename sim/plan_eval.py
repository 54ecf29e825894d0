"""Judge a plan document against the true scene: what an executor would run, checked exactly.

:func:`audit_plan` reads only the ``plan.json`` dict (versions 1 and 2,
docs/plan-format.md), turns it into the motions an executor runs
(:func:`sim.plan_motions.motions`), and measures them with an exact checker
(``sim.truth.TruthChecker``) and the region's ground truth
(:class:`sim.plan_audit.RegionTruth`):

* coverage: the share of the reachable true surface points within half the probe
  aperture of the contact path (the polyline through consecutive waypoints executed in
  contact);
* collisions (clearance ≤ 0 or self-contact) of every motion, sampled so that no joint
  moves more than ``resolution_rad`` between checked states: the raster (every waypoint
  and every in-contact step, the tool's patch at the interpolated tcp), each transfer
  (lift along tool z with the patch at the waypoint left, the joint path with no patch,
  the descent along tool z with the patch at the waypoint reached) and the approach
  (the joint path from the capture configuration, then the descent);
* configurations outside the joint ranges (capture, approach, joint path, transfers);
* whether an approach exists (the straight joint line from the capture configuration to
  the standoff configuration, and the descent, clear by the plan's margin, or the plan's
  own approach exactly free) and whether the plan has one;
* inconsistencies: a motion that does not start where the previous one ended.

Definitions in docs/planning-suite.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from backend.core.arrays import F64, Bool
from backend.core.transforms import make_T
from backend.robot import UR10E, RobotDescription, fk, load_tool_calibration

from .plan_audit import ExactChecker, RegionTruth, exact_collides
from .plan_motions import (
    MATCH_RAD,
    Motions,
    decimate,
    interpolate,
    motions,
    tcp_positions,
    tool_line,
)


@dataclass
class _Batch:
    """Configurations to check, each tagged with the motion it belongs to."""

    q: list[F64] = field(default_factory=list)
    patch: list[F64 | None] = field(default_factory=list)
    motion: list[NDArray[np.int64]] = field(default_factory=list)

    def add(self, Q: F64, motion: int | NDArray[np.int64], patch: F64 | None) -> None:
        """States (N, 6) of ``motion`` (one id, or (N,) ids) with patch centres (3,) or
        (N, 3), or None."""
        q = np.asarray(Q, dtype=np.float64).reshape(-1, 6)
        self.q.append(q)
        self.patch.append(None if patch is None else np.broadcast_to(patch, (len(q), 3)))
        self.motion.append(np.broadcast_to(np.asarray(motion, dtype=np.int64), (len(q),)))

    @property
    def size(self) -> int:
        return int(sum(len(q) for q in self.q))

    def run(self, checker: ExactChecker, n_motions: int, margin_m: float) -> Bool:
        """(n_motions,) True where a state of the motion collides (margin ``margin_m``).

        The first colliding state of each motion is kept in :attr:`first`
        (motion → (state (6,), patch centre (3,) or None)).
        """
        hit = np.zeros(n_motions, dtype=bool)
        self.first: dict[int, tuple[F64, F64 | None]] = {}
        for patched in (False, True):
            idx = [i for i, p in enumerate(self.patch) if (p is not None) == patched]
            if not idx:
                continue
            Q = np.concatenate([self.q[i] for i in idx])
            M = np.concatenate([self.motion[i] for i in idx])
            P = (
                np.concatenate([p for i in idx if (p := self.patch[i]) is not None])
                if patched
                else None
            )
            c = exact_collides(checker, Q, margin_m=margin_m, patch_centers=P)
            np.logical_or.at(hit, M[c], True)
            rows = np.nonzero(c)[0]
            for m, r in zip(*np.unique(M[rows], return_index=True), strict=True):
                if int(m) not in self.first:
                    self.first[int(m)] = (Q[rows[r]], None if P is None else P[rows[r]])
        return hit


def coverage(truth: RegionTruth, mv: Motions, radius_m: float) -> Bool:
    """(M,) True where a truth point lies within ``radius_m`` of the contact path."""
    P = mv.tool_poses[:, :3, 3]
    if len(P) == 0:
        return np.zeros(truth.n_points, dtype=bool)
    a_l, b_l = [P], [P]  # every waypoint (a lone one is its own path)
    k = np.nonzero(mv.contact)[0]
    a_l.append(P[k])
    b_l.append(P[k + 1])
    A, B = np.concatenate(a_l), np.concatenate(b_l)
    # split long steps so a point's candidate segments are found by midpoint radius
    L = np.linalg.norm(B - A, axis=1)
    parts = np.maximum(np.ceil(L / 0.01), 1).astype(np.int64)
    i = np.repeat(np.arange(len(A)), parts)
    j = np.concatenate([np.arange(p) for p in parts])
    t0, t1 = (j / parts[i])[:, None], ((j + 1) / parts[i])[:, None]
    A2, B2 = A[i] + t0 * (B[i] - A[i]), A[i] + t1 * (B[i] - A[i])
    tree = cKDTree(0.5 * (A2 + B2))
    pairs = tree.query_ball_point(truth.points, radius_m + 0.0051)
    out = np.zeros(truth.n_points, dtype=bool)
    rows = np.repeat(np.arange(truth.n_points), [len(p) for p in pairs])
    if rows.size == 0:
        return out
    cols = np.concatenate([np.asarray(p, dtype=np.int64) for p in pairs])
    x, a, b = truth.points[rows], A2[cols], B2[cols]
    ab = b - a
    t = np.clip(
        np.einsum("ij,ij->i", x - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18), 0, 1
    )
    d = np.linalg.norm(x - a - t[:, None] * ab, axis=1)
    np.logical_or.at(out, rows[d <= radius_m], True)
    return out


@dataclass(frozen=True)
class PlanAudit:
    """A plan measured against the true scene (see the module docstring).

    Attributes:
        coverage: Share of the reachable true surface points covered (NaN: none reachable).
        n_reachable: Reachable truth points.
        n_covered: Those within half the aperture of the contact path.
        region_covered: Share of all the region's truth points covered.
        collisions: Colliding motions per kind: ``raster`` (in-contact steps, and
            waypoints on no step), ``transfer``, ``approach``.
        n_motions: Motions per kind (same keys).
        out_of_range: Configurations of the document outside the joint ranges.
        n_configurations: Configurations the document holds.
        approach_found: The plan has an approach.
        approach_exists: An approach exists (see the module docstring).
        approach_free: The plan's approach is exactly free (False without one).
        inconsistent: Motions that do not start where the previous one ended
            (``transfer_start``, ``transfer_end``, ``approach_start``, ``approach_end``) and
            Cartesian legs the IK cannot follow (``tool_line``).
        plan_time_s: ``timings_ms.total`` [s].
        n_checked: States checked exactly.
        first_collision: Per colliding kind, its first colliding state: ``at`` (the
            waypoint of a raster motion — a step's first — or the ``before`` of a transfer),
            ``tcp`` position [m], ``self`` contact, ``clearance_m`` to the scene.
    """

    coverage: float
    n_reachable: int
    n_covered: int
    region_covered: float
    collisions: dict[str, int]
    n_motions: dict[str, int]
    out_of_range: int
    n_configurations: int
    approach_found: bool
    approach_exists: bool
    approach_free: bool
    inconsistent: dict[str, int]
    plan_time_s: float
    n_checked: int
    first_collision: dict[str, Any] = field(default_factory=dict)

    @property
    def n_collisions(self) -> int:
        return int(sum(self.collisions.values()))

    def to_dict(self) -> dict[str, Any]:
        return {
            "coverage": None if np.isnan(self.coverage) else round(self.coverage, 5),
            "n_reachable": self.n_reachable,
            "n_covered": self.n_covered,
            "region_covered": round(self.region_covered, 5),
            "collisions": dict(self.collisions),
            "n_motions": dict(self.n_motions),
            "out_of_range": self.out_of_range,
            "n_configurations": self.n_configurations,
            "approach_found": self.approach_found,
            "approach_exists": self.approach_exists,
            "approach_free": self.approach_free,
            "inconsistent": dict(self.inconsistent),
            "plan_time_s": round(self.plan_time_s, 4),
            "n_checked": self.n_checked,
            "first_collision": self.first_collision,
        }


def _describe(
    checker: ExactChecker,
    q: F64,
    patch: F64 | None,
    at: int | None,
    tool: str,
    robot: RobotDescription,
) -> dict[str, Any]:
    """A colliding state for the report: where, its tcp, self-contact, clearance."""
    out: dict[str, Any] = {
        "at": at,
        "tcp": np.round(tcp_positions(q[None], tool, robot)[0], 4).tolist(),
        "self": bool(checker.self_collides(q[None])[0]),
    }
    clearance = getattr(checker, "env_clearance", None)
    if clearance is not None:
        d = clearance(q[None], patch_centers=None if patch is None else patch[None])
        out["clearance_m"] = round(float(d[0]), 5)
    return out


def _pose_matches(T_a: F64, T_b: F64) -> bool:
    return bool(
        np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]) < 1e-4
        and np.abs(T_a[:3, :3] - T_b[:3, :3]).max() < 1e-4
    )


def audit_plan(
    doc: dict[str, Any],
    truth: RegionTruth,
    checker: ExactChecker,
    *,
    capture_q: F64 | None = None,
    tool: str = "cw_probe",
    robot: RobotDescription = UR10E,
    resolution_rad: float = 0.01,
) -> PlanAudit:
    """Measure a plan document against the case's ground truth (see the module docstring).

    Args:
        doc: The ``plan.json`` document.
        truth: The region's ground truth (its margin must be the plan's).
        checker: Exact checker of the station's true scene.
        capture_q: The capture configuration, for documents that do not name it.
        tool: Tool calibration name.
        robot: Arm description (joint ranges).
        resolution_rad: Largest joint step between checked states [rad].

    Raises:
        ValueError: If the truth was computed for another margin than the plan's.
    """
    mv = motions(doc, capture_q)
    if abs(mv.margin_m - truth.margin_m) > 1e-12:
        raise ValueError(
            f"the truth's reach was computed for margin {truth.margin_m} m, the plan uses "
            f"{mv.margin_m} m"
        )
    cal = load_tool_calibration(tool)
    res = float(resolution_rad)
    Q, T = mv.joint_path, mv.tool_poses
    K = len(Q)
    P = T[:, :3, 3]
    inc = dict.fromkeys(
        ("transfer_start", "transfer_end", "approach_start", "approach_end", "tool_line"), 0
    )
    exact, strict = _Batch(), _Batch()
    # raster: motions 0..K-1 the waypoints, K..K+S-1 the in-contact steps
    steps = np.nonzero(mv.contact)[0]
    S = len(steps)
    exact.add(Q, np.arange(K), P)
    if S:
        n = np.maximum(np.ceil(np.abs(Q[steps + 1] - Q[steps]).max(axis=1) / res), 1)
        n = n.astype(np.int64)
        rep = np.repeat(np.arange(S), n - 1)
        if rep.size:
            j = np.concatenate([np.arange(1, m) for m in n])
            t = (j / n[rep])[:, None]
            X = Q[steps[rep]] + t * (Q[steps[rep] + 1] - Q[steps[rep]])
            exact.add(X, K + rep, tcp_positions(X, tool, robot))
    base = K + S
    for i, tr in enumerate(mv.transfers):
        k, m_id = tr.before, base + i
        lift, ok1 = tool_line(Q[k - 1], T[k - 1], -tr.standoff_m, tool=tool, robot=robot)
        exact.add(decimate(lift, res), m_id, P[k - 1])
        path = tr.path
        if path is None:  # version 1: the executor's joint move to the next standoff
            above, _ = tool_line(Q[k], T[k], -tr.standoff_m, tool=tool, robot=robot)
            path = np.vstack([lift[-1], above[-1]])
        elif np.abs(path[0] - lift[-1]).max() > MATCH_RAD:
            inc["transfer_start"] += 1
            path = np.vstack([lift[-1], path])
        exact.add(interpolate(path, res)[0], m_id, None)
        T_top = fk(path[-1], robot)[0] @ cal.T_flange_tcp
        T_goal = T[k] @ make_T(np.eye(3), [0.0, 0.0, -tr.standoff_m])
        down, ok2 = tool_line(path[-1], T_top, tr.standoff_m, tool=tool, robot=robot)
        if not _pose_matches(T_top, T_goal) or np.abs(down[-1] - Q[k]).max() > MATCH_RAD:
            inc["transfer_end"] += 1
        inc["tool_line"] += int(not ok1) + int(not ok2)
        exact.add(decimate(down, res), m_id, P[k])
    a_id = base + len(mv.transfers)
    n_all = a_id + 1
    sd = mv.approach_standoff_m
    A = mv.approach
    if A is not None:
        if np.abs(A[0] - mv.capture_q).max() > MATCH_RAD:
            inc["approach_start"] += 1
            A = np.vstack([mv.capture_q, A])
        exact.add(interpolate(A, res)[0], a_id, None)
        T_top = fk(A[-1], robot)[0] @ cal.T_flange_tcp
        down, ok = tool_line(A[-1], T_top, sd, tool=tool, robot=robot)
        T_goal = T[0] @ make_T(np.eye(3), [0.0, 0.0, -sd])
        if not _pose_matches(T_top, T_goal) or np.abs(down[-1] - Q[0]).max() > MATCH_RAD:
            inc["approach_end"] += 1
        inc["tool_line"] += int(not ok)
        exact.add(decimate(down, res), a_id, P[0])
        q_stand = A[-1]
    else:
        up, ok = tool_line(Q[0], T[0], -sd, tool=tool, robot=robot)
        q_stand = up[-1]
    hit = exact.run(checker, n_all, 0.0)
    first: dict[str, Any] = {}
    for kind, lo, hi in (("raster", 0, base), ("transfer", base, a_id), ("approach", a_id, n_all)):
        ids = [m for m in sorted(exact.first) if lo <= m < hi]
        if ids:
            m = ids[0]
            if kind == "raster":
                at: int | None = m if m < K else int(steps[m - K])
            else:
                at = mv.transfers[m - base].before if kind == "transfer" else 0
            first[kind] = _describe(checker, *exact.first[m], at, tool, robot)
    on_step = np.zeros(K, dtype=bool)
    on_step[steps] = True
    on_step[steps + 1] = True
    step_hit = hit[K:base] | hit[steps] | hit[steps + 1]
    raster_hit = int(step_hit.sum() + (hit[:K] & ~on_step).sum())
    approach_free = A is not None and not hit[a_id]
    exists = approach_free
    if not exists:  # the straight line, then the descent, clear by the margin
        line = interpolate(np.vstack([mv.capture_q, q_stand]), res)[0]
        strict.add(line, 0, None)
        T_top = fk(q_stand, robot)[0] @ cal.T_flange_tcp
        down, ok_line = tool_line(q_stand, T_top, sd, tool=tool, robot=robot)
        strict.add(decimate(down, res), 0, P[0])
        exists = ok_line and not bool(strict.run(checker, 1, mv.margin_m)[0])
    # joint ranges of every configuration the document holds
    confs = [mv.capture_q[None], Q]
    if mv.approach is not None:
        confs.append(mv.approach)
    confs += [t.path for t in mv.transfers if t.path is not None]
    C = np.concatenate(confs)
    q_lo, q_hi = robot.q_min - 1e-9, robot.q_max + 1e-9
    out = np.any((q_lo > C) | (q_hi < C), axis=1)
    cov = coverage(truth, mv, 0.5 * float(np.min(cal.probe_face_size)))
    n_reach = int(truth.reachable.sum())
    n_cov = int((cov & truth.reachable).sum())
    return PlanAudit(
        coverage=n_cov / n_reach if n_reach else float("nan"),
        n_reachable=n_reach,
        n_covered=n_cov,
        region_covered=float(cov.mean()) if truth.n_points else 0.0,
        collisions={
            "raster": raster_hit,
            "transfer": int(hit[base:a_id].sum()),
            "approach": int(approach_free is False and A is not None),
        },
        n_motions={
            "raster": int(S + (~on_step).sum()),
            "transfer": len(mv.transfers),
            "approach": int(A is not None),
        },
        out_of_range=int(out.sum()),
        n_configurations=len(C),
        approach_found=A is not None,
        approach_exists=exists,
        approach_free=bool(approach_free),
        inconsistent=inc,
        first_collision=first,
        plan_time_s=float(doc.get("timings_ms", {}).get("total", float("nan"))) / 1e3,
        n_checked=exact.size + strict.size,
    )


__all__ = ["PlanAudit", "audit_plan", "coverage"]
