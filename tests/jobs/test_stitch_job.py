"""The ``stitch`` job on a session's stored captures, on SQLite and PostgreSQL."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from sqlalchemy.orm import Session, sessionmaker

from backend.core.transforms import invert_T
from backend.db import crud
from backend.jobs import JobContext, lifecycle, submit
from backend.jobs.capture_io import CAPTURE_MEDIA_TYPES, save_capture_files
from backend.jobs.kinds import load_kinds
from backend.jobs.kinds_stitch import StitchParams, stitch_job
from backend.stitching import StitchingError
from backend.storage import ArtifactStore

from .support import fast_settings

load_kinds()
CODE_SIZE_M = 0.12121212
SHOTS = {0: ("M2",), 1: ("M2", "M4"), 2: ("M4",)}


@pytest.fixture(scope="module")
def capture_dirs(tmp_path_factory: pytest.TempPathFactory) -> dict[int, list[Path]]:
    """Per station its code shots of hull_section (realistic errors), written once."""
    from sim.capture import REALISTIC, capture_marker, write_capture
    from sim.scene import load_scene
    from sim.world import build_world

    world = build_world(load_scene("hull_section"))
    root = tmp_path_factory.mktemp("shots")
    out: dict[int, list[Path]] = {}
    for k, codes in SHOTS.items():
        for j, code in enumerate(codes):
            cap = capture_marker(
                world, k, f"hullscan:hull_section:{code}", seed=10 * k + j, errors=REALISTIC
            )
            out.setdefault(k, []).append(write_capture(cap, root / f"s{k}_{code}"))
    return out


class _Sink:
    def publish(self, event: Any) -> None:
        pass


def _context(
    factory: sessionmaker[Session],
    store: ArtifactStore,
    tmp: Path,
    *,
    events: Any = None,
    timeout_s: float = 60.0,
) -> JobContext:
    with factory() as session:
        job = submit(session, kind="selftest.sleep", params={}, max_attempts=1)
        job_id = job.id
    assert lifecycle.claim(factory, job_id=job_id, worker_id="w") is not None
    return JobContext(
        job_id=job_id,
        attempt=1,
        settings=fast_settings(tmp, "sqlite://"),
        session_factory=factory,
        store=store,
        events=events or _Sink(),
        timeout_s=timeout_s,
    )


def test_a_session_is_stitched_and_its_stations_placed(
    factory: sessionmaker[Session], capture_dirs: dict[int, list[Path]], tmp_path: Path
) -> None:
    store = ArtifactStore(tmp_path / "artifacts")
    with factory() as session:
        insp = crud.create_session(session, operator="test")
        stations = [crud.create_station(session, session_id=insp.id, index=k) for k in SHOTS]
        for st in stations:
            for d in capture_dirs[st.index]:
                files = {n: (d / n).read_bytes() for n in CAPTURE_MEDIA_TYPES}
                save_capture_files(
                    session,
                    store,
                    files,
                    source="simulator",
                    session_id=insp.id,
                    station_id=st.id,
                )
        crud.set_station_pose(session, station_id=stations[2].id, T_world_base=np.eye(4))
        session.commit()
        session_id, station_ids = insp.id, [s.id for s in stations]
    ctx = _context(factory, store, tmp_path)
    params = StitchParams(session_id=session_id, code_size_m=CODE_SIZE_M)
    out = stitch_job(ctx, params)
    assert out["n_links"] == 2 and out["n_placed"] == 3 and out["unlinked"] == []
    doc = json.loads(store.path(out["stitch_digest"]).read_text())
    assert doc["format"] == "hullscan.stitch" and doc["reference"] == "1"
    from sim.scene import load_scene
    from sim.world import build_world

    world = build_world(load_scene("hull_section"))
    with factory() as session:
        result = crud.latest_stitch_result(session, session_id=session_id)
        assert result is not None and result.id == out["stitch_id"]
        assert result.summary["reference"] == "1"
        for k, sid in enumerate(station_ids):
            T = np.asarray(crud.get_station(session, station_id=sid).T_world_base)
            truth = world.T_base_cell(1) @ invert_T(world.T_base_cell(k))
            p = np.array([0.8, 0.0, 0.0, 1.0])
            assert np.linalg.norm((T - truth) @ p) < 0.002, k  # measured: 1.65 and 0.51 mm


def _empty_session(factory: sessionmaker[Session]) -> str:
    """The id of a new session with no station, capture or stitch."""
    with factory() as session:
        insp = crud.create_session(session)
        session.commit()
        return insp.id


def test_a_session_without_station_captures_is_a_clear_error(
    factory: sessionmaker[Session], tmp_path: Path
) -> None:
    store = ArtifactStore(tmp_path / "artifacts")
    session_id = _empty_session(factory)
    ctx = _context(factory, store, tmp_path)
    with pytest.raises(StitchingError, match="no capture taken from one of its stations"):
        stitch_job(ctx, StitchParams(session_id=session_id, code_size_m=CODE_SIZE_M))
