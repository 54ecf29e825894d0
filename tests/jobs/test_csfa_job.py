"""The ``csfa`` job kind: a discovery run in the simulated cell, its points stored as
artifacts and streamed as events; a start off the part is refused as bad params."""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from sqlalchemy.orm import Session, sessionmaker

from backend.jobs import InvalidJobParamsError
from backend.jobs.kinds_csfa import CsfaParams, csfa_job
from backend.storage import ArtifactStore

from .test_stitch_job import _context

pytestmark = pytest.mark.slow


class _Events:
    def __init__(self) -> None:
        self.seen: list[dict[str, Any]] = []

    def publish(self, event: dict[str, Any]) -> None:
        self.seen.append(event)


def test_a_bowl_is_discovered_and_its_points_stored(
    factory: sessionmaker[Session], tmp_path: Path
) -> None:
    store = ArtifactStore(tmp_path / "artifacts")
    events = _Events()
    ctx = _context(factory, store, tmp_path, events=events, timeout_s=600.0)
    params = CsfaParams(scene="bowl", start_point=(0.75, 0.0, 0.05), spacing=0.08, kappa_max=3.0)
    out = csfa_job(ctx, params)
    s = out["summary"]
    assert s["stopped_because"] == "complete" and s["n_points"] >= 5
    assert s["truth"]["dist_max_m"] < 2e-4
    with np.load(io.BytesIO(store.read_bytes(out["artifacts"]["points.npz"]))) as z:
        assert z["p"].shape == (s["n_points"], 3) and z["n"].shape == (s["n_points"], 3)
    assert (
        json.loads(store.read_bytes(out["artifacts"]["summary.json"]))["n_points"] == s["n_points"]
    )
    topics = [e.get("topic") for e in events.seen if e.get("type") == "telemetry"]
    assert topics.count("csfa.point") == s["n_points"] and "robot.state" in topics


def test_a_start_off_the_part_is_refused_as_bad_params(
    factory: sessionmaker[Session], tmp_path: Path
) -> None:
    ctx = _context(factory, ArtifactStore(tmp_path / "artifacts"), tmp_path, timeout_s=600.0)
    with pytest.raises(InvalidJobParamsError, match="off the part"):
        csfa_job(ctx, CsfaParams(scene="aerofoil", start_point=(0.8, 0.0, 0.40)))
