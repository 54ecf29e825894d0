"""Valid documents for tests that need one without running the planner."""

from __future__ import annotations

from typing import Any

import numpy as np


def _timed(path: list[Any]) -> dict[str, Any]:
    """Rest-to-rest times of 1 s a segment for a joint path."""
    n = len(path)
    return {"times": [float(i) for i in range(n)], "used_rrt": False, "duration_s": n - 1.0}


def complete_plan(doc: dict[str, Any]) -> dict[str, Any]:
    """A valid version-2 ``plan.json`` from a partial one: what a test leaves out is
    filled in (waypoint fields, timings of the approach and transfers, one chain, a
    candidate, no rejection); what it gives stands."""
    q = doc["joint_path"]
    k = len(q)
    out: dict[str, Any] = {
        "format": "hullscan.plan",
        "version": 2,
        "frame": "base",
        "units": {"length": "m", "angle": "rad", "time": "s"},
        "options": {},
        "meta": {},
        "approach": None,
        "transfers": [],
        "chains": [{"first": 0, "count": k, "branch": 0, "gen_count": k, "cost": 0.0}],
        "strategy": "closest",
        "chosen_candidate": 0,
        "candidates": [{"q": list(q[0]), "branch": 0, "gen_count": k, "cost": 0.0}],
        "rejected": [],
        "timings_ms": {},
    } | doc
    T = np.asarray(out["tool_poses"], dtype=np.float64)
    out["waypoints"] = [
        {
            "index": i,
            "p": T[i, :3, 3].tolist(),
            "n": (-T[i, :3, 2]).tolist(),
            "segment": 0,
            "line": 0,
            "interpolated": False,
            "pixel": [float(i), 0.0],
            "chain": 0,
        }
        | w
        for i, w in enumerate(out.get("waypoints") or [{}] * k)
    ]
    ap = out["approach"]
    if ap is not None:
        out["approach"] = (
            _timed(ap["path"])
            | {"length_rad": 1.0, "checked_resolution_rad": 0.01, "standoff_m": 0.05}
            | ap
        )
    out["transfers"] = [
        _timed(t["path"]) | {"kind": "line", "standoff_m": 0.02} | t for t in out["transfers"]
    ]
    return out


def tiny_plan_document(
    points: list[list[float]], q: list[list[float]], **changes: Any
) -> dict[str, Any]:
    """A valid version-2 ``plan.json`` of waypoints ``points`` (K, 3) with normals +z
    (tool z down), configurations ``q`` (K, 6), one chain, no approach, no transfer;
    ``changes`` replaces top-level keys."""
    T = np.tile(np.diag([1.0, -1.0, -1.0, 1.0]), (len(points), 1, 1))
    T[:, :3, 3] = points
    return complete_plan({"tool_poses": T.tolist(), "joint_path": q, **changes})
