"""The result of planning: :class:`Plan` and its ``plan.json`` dictionary.

Owns :class:`Plan` (the raster, the configuration-space plan, the approach, segments,
options, timings and metadata of one planned scan) and its serialisation
(:meth:`Plan.to_dict`, :meth:`Plan.write`; the format is docs/plan-format.md, checked by
its document model :class:`backend.formats.PlanDocument`). Positions are in the base
frame [m], angles [rad], times [s].
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from backend.core.arrays import F64
from backend.formats import PLAN_FORMAT, PLAN_VERSION, PlanDocument

from .approach import Approach
from .cspace import CSpacePlan, Rejection
from .raster import RasterPath
from .transfers import Transfer

"""Version of the ``plan.json`` format written."""


@dataclass(frozen=True)
class Plan:
    """A collision-checked scan plan.

    Attributes:
        raster: Every raster waypoint (before rejection), in snake order.
        cspace: Alg. 3 result (kept waypoints, their configurations, chains, transfers).
        approach: Path from the capture configuration to the standoff above the first
            waypoint (None when none was found; ``meta["approach_error"]`` says why).
        segment: (K,) segment id of each kept waypoint (a rejected waypoint splits).
        options: The options the plan was made with.
        timings_ms: Wall time per stage [ms].
        meta: Capture metadata (scene, station), counts, coverage, duration estimate.
    """

    raster: RasterPath
    cspace: CSpacePlan
    approach: Approach | None
    segment: NDArray[np.int64]
    options: dict[str, Any]
    timings_ms: dict[str, float]
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def waypoint_index(self) -> NDArray[np.int64]:
        """(K,) raster indices of the kept waypoints, in order."""
        return self.cspace.waypoint_index

    @property
    def tool_poses(self) -> F64:
        """(K, 4, 4) T_base_tcp of the kept waypoints."""
        return self.cspace.tool_poses

    @property
    def joint_path(self) -> F64:
        """(K, 6) configuration at each kept waypoint [rad]."""
        return self.cspace.joint_path

    @property
    def transfers(self) -> tuple[Transfer, ...]:
        """The lift–move–descend transfers, in order."""
        return self.cspace.transfers

    def to_dict(self) -> dict[str, Any]:
        """The ``plan.json`` document (see docs/plan-format.md)."""
        r, c = self.raster, self.cspace
        idx = c.waypoint_index
        chain_of = np.zeros(idx.size, dtype=np.int64)
        for k, ch in enumerate(c.chains):
            chain_of[ch.first : ch.first + ch.count] = k
        wps = [
            {
                "index": int(i),
                "p": r.points[i].tolist(),
                "n": r.normals[i].tolist(),
                "segment": int(s),
                "line": int(r.line[i]),
                "interpolated": bool(r.interpolated[i]),
                "pixel": r.pixels[i].tolist(),
                "chain": int(ch),
            }
            for i, s, ch in zip(idx, self.segment, chain_of, strict=True)
        ]
        ap = None
        if self.approach is not None:
            ap = {
                "path": self.approach.path.tolist(),
                "times": self.approach.times.tolist(),
                "used_rrt": self.approach.used_rrt,
                "duration_s": self.approach.duration_s,
                "length_rad": self.approach.length_rad,
                "checked_resolution_rad": self.approach.checked_resolution_rad,
                "standoff_m": self.approach.standoff_m,
            }
        doc = {
            "format": PLAN_FORMAT,
            "version": PLAN_VERSION,
            "frame": "base",
            "units": {"length": "m", "angle": "rad", "time": "s"},
            "options": self.options,
            "meta": self.meta,
            "waypoints": wps,
            "tool_poses": self.tool_poses.tolist(),
            "joint_path": c.joint_path.tolist(),
            "approach": ap,
            "chains": [
                {
                    "first": ch.first,
                    "count": ch.count,
                    "branch": ch.branch,
                    "gen_count": ch.gen_count,
                    "cost": ch.cost,
                }
                for ch in c.chains
            ],
            "transfers": [_transfer(t) for t in c.transfers],
            "strategy": c.strategy,
            "chosen_candidate": c.chosen,
            "candidates": [
                {"q": k.q.tolist(), "branch": k.branch, "gen_count": k.gen_count, "cost": k.cost}
                for k in c.candidates
            ],
            "rejected": [_rejection(r, rej) for rej in c.rejected],
            "timings_ms": self.timings_ms,
        }
        PlanDocument.model_validate(doc)  # what every reader will check, checked here
        return doc

    def write(self, path: str | Path) -> Path:
        """Write ``plan.json``; returns the path."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(self.to_dict(), indent=1))
        return p


def _transfer(t: Transfer) -> dict[str, Any]:
    """A transfer's ``plan.json`` entry."""
    return {
        "before": t.before,
        "kind": t.kind,
        "standoff_m": t.standoff_m,
        "path": t.path.tolist(),
        "times": t.times.tolist(),
        "used_rrt": t.used_rrt,
        "duration_s": t.duration_s,
    }


def _rejection(r: RasterPath, rej: Rejection) -> dict[str, Any]:
    """A rejected waypoint's ``plan.json`` entry."""
    return {
        "index": rej.index,
        "p": r.points[rej.index].tolist(),
        "segment": int(r.segment[rej.index]),
        "reason": rej.reason,
        "detail": rej.detail,
    }
