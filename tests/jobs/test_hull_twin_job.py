"""The ``hull_twin`` job: a stitched session's station twins merged, on SQLite and PostgreSQL."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from sqlalchemy.orm import Session, sessionmaker

from backend.db import crud
from backend.jobs.kinds_hull import HullTwinParams, hull_twin_job
from backend.reconstruction import ReconstructionError, load_twin
from backend.storage import ArtifactStore
from tests.reconstruction.test_hull_twin import _station, stitch_doc

from .test_stitch_job import _context, _empty_session


def _put(session: Session, store: ArtifactStore, data: bytes, media: str) -> str:
    info = store.put_bytes(data)
    crud.register_artifact(session, info=info, media_type=media, original_name="f")
    return info.digest


def test_the_session_twins_merge_into_a_hull_twin(
    factory: sessionmaker[Session], tmp_path: Path
) -> None:
    store = ArtifactStore(tmp_path / "artifacts")
    rng = np.random.default_rng(0)
    parts = [_station("0", 0.0, 0.3, 0.3, rng), _station("1", 0.25, 0.55, 0.55, rng)]
    with factory() as session:
        insp = crud.create_session(session)
        doc = stitch_doc(parts)
        digest = _put(session, store, doc.model_dump_json().encode(), "application/json")
        crud.create_stitch_result(session, session_id=insp.id, artifact_digest=digest)
        for p in parts:
            st = crud.create_station(session, session_id=insp.id, index=int(p.station))
            ply, _ = p.twin.export(tmp_path / f"twin{p.station}")
            scan = crud.create_scan(session, station_id=st.id, state="completed")
            crud.create_twin(
                session,
                scan_id=scan.id,
                ply_digest=_put(session, store, ply.read_bytes(), "application/x-ply"),
            )
        # a third station, placed nowhere and never scanned
        crud.create_station(session, session_id=insp.id, index=2)
        session.commit()
        session_id = insp.id
    out = hull_twin_job(_context(factory, store, tmp_path), HullTwinParams(session_id=session_id))
    assert out["stations"] == ["0", "1"] and out["stations_without_scan"] == []
    assert out["area_m2"]["scanned"] == pytest.approx(0.55 * 0.6, rel=0.03)
    hull = load_twin(store.path(out["ply_digest"]))
    assert set(np.unique(hull.layers["station"])) == {0.0, 1.0}
    with factory() as session:
        twins, _ = crud.list_twins(session, session_id=session_id)
        mine = [t for t in twins if t.id == out["twin_id"]]
        assert mine and mine[0].scan_id is None and mine[0].metrics["reference"] == "0"


def test_an_unstitched_session_is_a_clear_error(
    factory: sessionmaker[Session], tmp_path: Path
) -> None:
    store = ArtifactStore(tmp_path / "artifacts")
    session_id = _empty_session(factory)
    with pytest.raises(ReconstructionError, match="not been stitched yet"):
        hull_twin_job(_context(factory, store, tmp_path), HullTwinParams(session_id=session_id))
