"""The CSFA output directory (docs/csfa-format.md): ``points.npz`` and ``summary.json``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from .config import CsfaResult


def summary_of(result: CsfaResult, **extra: Any) -> dict[str, Any]:
    """The ``summary.json`` mapping of a run (``extra`` keys are added as given)."""
    return {
        "sim_time_s": round(result.sim_time_s, 3),
        "n_points": len(result.p),
        "spacing_m": result.spacing_m,
        "voxel_m": result.voxel_m,
        "stopped_because": result.stopped_because,
        "failed_visits": result.failed,
        "unreachable_points": result.unreachable,
        "safe_point_moves": result.safe_moves,
        **extra,
    }


def write_csfa_dir(result: CsfaResult, out: Path | str, **extra: Any) -> dict[str, Any]:
    """Write ``points.npz`` (p, n, t, hits, q) and ``summary.json`` into ``out``.

    Returns:
        The summary written.
    """
    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        d / "points.npz", p=result.p, n=result.n, t=result.t, hits=result.hits, q=result.q
    )
    summary = summary_of(result, **extra)
    (d / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary
