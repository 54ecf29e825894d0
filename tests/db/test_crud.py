"""CRUD round trips on SQLite and PostgreSQL, QR lookup and a part's history."""

from __future__ import annotations

import hashlib
from datetime import UTC, datetime, timedelta

import numpy as np
import pytest
import sqlalchemy as sa
from sqlalchemy.orm import Session

from backend.core.errors import ConflictError, InvalidInputError, NotFoundError
from backend.core.transforms import make_T, rpy_to_matrix
from backend.db import crud
from backend.db.errors import DbError, InvalidRecordError, RecordConflictError
from backend.db.models import Artifact, Capture, Job, Part, QrMarker, Scan, ScanState, Station
from backend.storage import ArtifactInfo

INTRINSICS = {"width": 1280, "height": 720, "fx": 920.0, "fy": 918.5, "cx": 640.2, "cy": 359.8}
T0 = datetime(2025, 3, 1, 8, 0, tzinfo=UTC)


def _artifact(db: Session, text: str, media_type: str = "image/png") -> str:
    data = text.encode()
    info = ArtifactInfo(hashlib.sha256(data).hexdigest(), len(data))
    return crud.register_artifact(db, info=info, media_type=media_type).digest


def _pose(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return make_T(rpy_to_matrix(rng.uniform(-np.pi, np.pi, 3)), rng.uniform(-2, 2, 3))


def test_part_and_markers_round_trip(db: Session) -> None:
    part = crud.create_part(db, name="Lifeboat hull 7", description="GFRP", payloads=["HS:7:A"])
    crud.add_marker(db, part_id=part.id, payload="HS:7:B", label="stern", size_m=0.08)
    db.commit()
    db.expunge_all()

    got = crud.get_part(db, part_id=part.id)
    assert (got.name, got.description) == ("Lifeboat hull 7", "GFRP")
    assert [m.payload for m in got.markers] == ["HS:7:A", "HS:7:B"]
    assert got.markers[1].size_m == pytest.approx(0.08)
    assert len(got.id) == 32 and int(got.id, 16) >= 0
    assert got.created_at.tzinfo is not None
    assert crud.get_part_by_payload(db, payload="HS:7:B").id == part.id
    assert crud.get_marker_by_payload(db, payload="HS:7:A").part_id == part.id


def test_qr_lookup_errors(db: Session) -> None:
    part = crud.create_part(db, name="panel", payloads=["P-1"])
    other = crud.create_part(db, name="other")
    with pytest.raises(RecordConflictError, match=f"already belongs to part {part.id}") as err:
        crud.add_marker(db, part_id=other.id, payload="P-1")
    assert isinstance(err.value, ConflictError) and isinstance(err.value, DbError)
    with pytest.raises(NotFoundError, match="no part carries a QR marker 'P-2'"):
        crud.get_part_by_payload(db, payload="P-2")
    with pytest.raises(NotFoundError, match="part 'nope' not found"):
        crud.get_part(db, part_id="nope")
    with pytest.raises(InvalidInputError, match="non-empty"):
        crud.add_marker(db, part_id=part.id, payload="  ")
    # A payload is an exact key: a prefix does not match.
    with pytest.raises(NotFoundError):
        crud.get_part_by_payload(db, payload="P-")


def test_unique_payload_enforced_by_database(db: Session) -> None:
    part = crud.create_part(db, name="a", payloads=["dup"])
    db.commit()
    db.add(QrMarker(part_id=part.id, payload="dup"))
    with pytest.raises(sa.exc.IntegrityError):
        db.flush()


def test_list_parts_search_and_paging(db: Session) -> None:
    for i in range(7):
        p = crud.create_part(db, name=f"hull {i}", payloads=[f"QR-{i:03d}"])
        p.created_at = T0 + timedelta(minutes=i)
    crud.create_part(db, name="rudder 50%_off", payloads=["XYZ"])
    db.commit()

    items, count = crud.list_parts(db, limit=3)
    assert count == 8 and len(items) == 3
    items, count = crud.list_parts(db, search="HULL", offset=2, limit=2)
    assert count == 7
    assert [p.name for p in items] == ["hull 4", "hull 3"]  # newest first
    items, count = crud.list_parts(db, search="qr-005")  # by payload, case-insensitive
    assert count == 1 and items[0].name == "hull 5"
    assert crud.list_parts(db, search="50%_")[1] == 1  # % and _ are literal
    assert crud.list_parts(db, search="r_d")[1] == 0  # would match "rud" as a wildcard
    assert crud.list_parts(db, search="h%7")[1] == 0
    assert crud.list_parts(db, search="nothing")[1] == 0
    with pytest.raises(InvalidRecordError, match="limit"):
        crud.list_parts(db, limit=0)


def test_register_artifact_is_idempotent(db: Session) -> None:
    info = ArtifactInfo("ab" * 32, 123)
    a = crud.register_artifact(db, info=info, media_type="image/png", original_name="rgb.png")
    b = crud.register_artifact(db, info=info)
    db.commit()
    assert a is b
    assert db.scalar(sa.select(sa.func.count()).select_from(Artifact)) == 1
    assert crud.get_artifact(db, digest="ab" * 32).original_name == "rgb.png"
    with pytest.raises(RecordConflictError, match="cannot have two sizes"):
        crud.register_artifact(db, info=ArtifactInfo("ab" * 32, 124))
    with pytest.raises(InvalidRecordError, match="64 lowercase"):
        crud.register_artifact(db, info=ArtifactInfo("../etc/passwd", 1))


def test_session_station_capture_round_trip(db: Session) -> None:
    part = crud.create_part(db, name="hull", payloads=["H"])
    insp = crud.create_session(db, part_id=part.id, operator="ana", notes="dry dock 2")
    s0 = crud.create_station(db, session_id=insp.id, scene="hull_cell", sim_station="port")
    s1 = crud.create_station(db, session_id=insp.id)
    assert (s0.index, s1.index) == (0, 1)
    with pytest.raises(RecordConflictError, match="already has station 1"):
        crud.create_station(db, session_id=insp.id, index=1)
    T = _pose(1)
    crud.set_station_pose(db, station_id=s1.id, T_world_base=T)
    rgb, depth = _artifact(db, "rgb"), _artifact(db, "depth")
    cap = crud.create_capture(
        db,
        station_id=s1.id,
        rgb_digest=rgb,
        depth_digest=depth,
        depth_scale_m=1e-4,
        intrinsics={**INTRINSICS, "distortion": [0.1, -0.2, 0.0, 0.0, 0.01]},
        source="simulator",
        scene="hull_cell",
        T_base_camera=_pose(2),
        T_base_flange=_pose(3),
        joint_positions=np.linspace(-1, 1, 6),
    )
    db.commit()
    db.expunge_all()

    got = crud.get_capture(db, capture_id=cap.id)
    assert got.session_id == insp.id and got.part_id == part.id  # derived from the station
    assert got.source.value == "simulator"
    assert got.intrinsics["width"] == 1280 and got.intrinsics["fx"] == pytest.approx(920.0)
    assert got.intrinsics["distortion"][1] == pytest.approx(-0.2)
    np.testing.assert_allclose(np.array(got.T_base_camera), _pose(2), atol=1e-12)
    np.testing.assert_allclose(got.joint_positions, np.linspace(-1, 1, 6))
    st = crud.get_station(db, station_id=s1.id)
    np.testing.assert_allclose(np.array(st.T_world_base), T, atol=1e-12)
    assert crud.get_station(db, station_id=s0.id).T_world_base is None
    assert [s.index for s in crud.list_stations(db, session_id=insp.id)] == [0, 1]
    assert crud.list_captures(db, part_id=part.id)[1] == 1

    done = crud.finish_session(db, session_id=insp.id)
    assert done.finished_at is not None and done.finished_at >= done.started_at
    with pytest.raises(RecordConflictError, match="already finished"):
        crud.finish_session(db, session_id=insp.id)


@pytest.mark.parametrize(
    ("T", "message"),
    [
        (np.eye(3), "shape"),
        (np.full((4, 4), np.nan), "finite"),
        (np.diag([1.0, 1.0, 1.0, 2.0]), "last row"),
        (np.diag([1.0, 1.0, -1.0, 1.0]), "determinant"),
        (np.diag([2.0, 1.0, 1.0, 1.0]), "orthonormal"),
    ],
)
def test_bad_poses_rejected(db: Session, T: np.ndarray, message: str) -> None:
    insp = crud.create_session(db)
    with pytest.raises(InvalidRecordError, match=message) as err:
        crud.create_station(db, session_id=insp.id, T_world_base=T)
    assert err.value.field == "T_world_base"


def test_capture_validation(db: Session) -> None:
    rgb = _artifact(db, "rgb")
    with pytest.raises(NotFoundError, match="is not registered") as err:
        crud.create_capture(db, rgb_digest="cd" * 32, intrinsics=INTRINSICS, source="upload")
    assert err.value.field == "rgb_digest"
    with pytest.raises(InvalidRecordError, match="lack \\['cy'\\]"):
        crud.create_capture(
            db,
            rgb_digest=rgb,
            intrinsics={k: v for k, v in INTRINSICS.items() if k != "cy"},
            source="upload",
        )
    with pytest.raises(InvalidRecordError, match="source must be one of"):
        crud.create_capture(db, rgb_digest=rgb, intrinsics=INTRINSICS, source="camera")
    with pytest.raises(InvalidRecordError, match="depth_scale_m"):
        crud.create_capture(
            db, rgb_digest=rgb, depth_digest=rgb, intrinsics=INTRINSICS, source="upload"
        )
    a = crud.create_session(db)
    b = crud.create_session(db)
    st = crud.create_station(db, session_id=a.id)
    with pytest.raises(RecordConflictError, match="contradicts station"):
        crud.create_capture(
            db,
            session_id=b.id,
            station_id=st.id,
            rgb_digest=rgb,
            intrinsics=INTRINSICS,
            source="upload",
        )
    # An upload with no session at all is fine.
    cap = crud.create_capture(db, rgb_digest=rgb, intrinsics=INTRINSICS, source="upload")
    assert cap.session_id is None and cap.part_id is None


def _workflow(db: Session) -> dict[str, str]:
    """A part inspected in one session, with rows timestamped out of insertion order."""
    part = crud.create_part(db, name="hull", payloads=["HULL-1", "HULL-2"])
    insp = crud.create_session(db, part_id=part.id, operator="ana", started_at=T0)
    station = crud.create_station(db, session_id=insp.id)
    job = Job(kind="reconstruct")
    db.add(job)
    db.flush()
    ids: dict[str, str] = {"part": part.id, "session": insp.id}
    # Created in reverse: the twin first, the capture last, to prove ordering is by time.
    cap = crud.create_capture(
        db,
        station_id=station.id,
        rgb_digest=_artifact(db, "rgb"),
        intrinsics=INTRINSICS,
        source="simulator",
        captured_at=T0 + timedelta(minutes=1),
    )
    plan = crud.create_plan(
        db,
        capture_id=cap.id,
        plan_digest=_artifact(db, "plan", "application/json"),
        params={"spacing_m": 0.03},
        n_waypoints=120,
        n_lines=8,
        path_length_m=4.2,
        reachable_fraction=0.97,
        created_at=T0 + timedelta(minutes=2),
    )
    scan = crud.create_scan(
        db,
        plan_id=plan.id,
        station_id=station.id,
        state="running",
        started_at=T0 + timedelta(minutes=3),
    )
    cscan = crud.create_cscan(
        db,
        scan_id=scan.id,
        kind="amplitude",
        image_digest=_artifact(db, "amp.png"),
        grid_digest=_artifact(db, "amp.npz", "application/x-npz"),
        meta={"unit": "dB"},
        created_at=T0 + timedelta(minutes=9),
    )
    stitch = crud.create_stitch_result(
        db,
        session_id=insp.id,
        artifact_digest=_artifact(db, "stitch", "application/json"),
        summary={"links": 1},
        created_at=T0 + timedelta(minutes=10),
    )
    twin = crud.create_twin(
        db,
        scan_id=scan.id,
        ply_digest=_artifact(db, "mesh.ply", "application/x-ply"),
        metrics={"coverage": 0.93},
        job_id=job.id,
        created_at=T0 + timedelta(minutes=11),
    )
    ids.update(capture=cap.id, plan=plan.id, scan=scan.id, cscan=cscan.id)
    ids.update(stitch=stitch.id, twin=twin.id, job=job.id, station=station.id)
    return ids


def test_results_round_trip(db: Session) -> None:
    ids = _workflow(db)
    db.commit()
    db.expunge_all()
    plan = crud.get_plan(db, plan_id=ids["plan"])
    assert plan.part_id == ids["part"] and plan.session_id == ids["session"]
    assert (plan.n_waypoints, plan.n_lines, plan.params) == (120, 8, {"spacing_m": 0.03})
    scan = crud.get_scan(db, scan_id=ids["scan"])
    assert scan.state is ScanState.running and scan.part_id == ids["part"]
    assert [c.kind.value for c in crud.list_cscans(db, scan_id=scan.id)] == ["amplitude"]
    tel = _artifact(db, "telemetry", "application/x-npz")
    crud.update_scan(
        db, scan_id=scan.id, state="completed", telemetry_digest=tel, summary={"duration_s": 212.0}
    )
    crud.update_scan(db, scan_id=scan.id, summary={"offset_std_m": 0.00036})
    db.commit()
    db.expunge_all()
    scan = crud.get_scan(db, scan_id=ids["scan"])
    assert scan.state is ScanState.completed and scan.finished_at is not None
    assert scan.telemetry_digest == tel
    assert scan.summary == {"duration_s": 212.0, "offset_std_m": 0.00036}
    with pytest.raises(RecordConflictError, match="already completed"):
        crud.update_scan(db, scan_id=scan.id, state="running")
    twin = crud.get_twin(db, twin_id=ids["twin"])
    assert (twin.scan_id, twin.session_id, twin.part_id) == (
        ids["scan"],
        ids["session"],
        ids["part"],
    )
    assert crud.latest_stitch_result(db, session_id=ids["session"]).id == ids["stitch"]  # type: ignore[union-attr]
    assert crud.list_twins(db, part_id=ids["part"])[1] == 1
    assert crud.list_scans(db, session_id=ids["session"])[1] == 1
    with pytest.raises(InvalidRecordError, match="kind must be one of"):
        crud.create_cscan(db, scan_id=scan.id, kind="colour", image_digest=tel)
    with pytest.raises(InvalidRecordError, match="scan_id or a session_id"):
        crud.create_twin(db, ply_digest=tel)
    with pytest.raises(NotFoundError, match="job 'ghost' not found"):
        crud.create_twin(db, scan_id=scan.id, ply_digest=tel, job_id="ghost")


def test_part_history_in_time_order(db: Session) -> None:
    ids = _workflow(db)
    # A second session of the same part, later, and a session of another part.
    later = crud.create_session(db, part_id=ids["part"], started_at=T0 + timedelta(days=1))
    other = crud.create_part(db, name="other", payloads=["OTHER"])
    crud.create_session(db, part_id=other.id, started_at=T0 + timedelta(minutes=5))
    db.commit()
    db.expunge_all()

    history = crud.part_history_by_payload(db, payload="HULL-2")
    assert [(e.kind, e.id) for e in history] == [
        ("session", ids["session"]),
        ("capture", ids["capture"]),
        ("plan", ids["plan"]),
        ("scan", ids["scan"]),
        ("cscan", ids["cscan"]),
        ("stitch", ids["stitch"]),
        ("twin", ids["twin"]),
        ("session", later.id),
    ]
    assert [e.at for e in history] == sorted(e.at for e in history)
    assert all(e.at.tzinfo is not None for e in history)
    assert history[0].at == T0 and history[0].title == "inspection session by ana"
    assert history[3].detail["state"] == "running"
    # A twin names the job that made it (its result holds the A-scans) and its metrics.
    assert history[6].detail["job_id"] == ids["job"]
    assert history[6].detail["metrics"] == {"coverage": 0.93}
    only = crud.part_history(db, part_id=ids["part"], kinds=["scan", "twin"])
    assert [e.kind for e in only] == ["scan", "twin"]
    assert crud.part_history(db, part_id=other.id)[0].kind == "session"
    with pytest.raises(InvalidRecordError, match="unknown history kinds"):
        crud.part_history(db, part_id=other.id, kinds=["bogus"])  # type: ignore[list-item]


def test_identify_part_later(db: Session) -> None:
    insp = crud.create_session(db, operator="bo")
    cap = crud.create_capture(
        db,
        session_id=insp.id,
        rgb_digest=_artifact(db, "x"),
        intrinsics=INTRINSICS,
        source="upload",
    )
    part = crud.create_part(db, name="found by QR", payloads=["LATE"])
    assert crud.part_history(db, part_id=part.id) == []
    crud.identify_session_part(db, session_id=insp.id, part_id=part.id)
    db.commit()
    assert db.get(Capture, cap.id).part_id == part.id  # type: ignore[union-attr]
    assert [e.kind for e in crud.part_history(db, part_id=part.id)] == ["session", "capture"]
    other = crud.create_part(db, name="x")
    with pytest.raises(RecordConflictError, match="already belongs to part"):
        crud.identify_session_part(db, session_id=insp.id, part_id=other.id)


def test_delete_part_cascades(db: Session) -> None:
    ids = _workflow(db)
    db.get(Job, ids["job"]).part_id = ids["part"]  # type: ignore[union-attr]
    db.commit()
    crud.delete_part(db, part_id=ids["part"])
    db.commit()
    db.expunge_all()
    for model in (Part, QrMarker, Station, Capture, Scan):
        assert db.scalar(sa.select(sa.func.count()).select_from(model)) == 0, model
    job = db.get(Job, ids["job"])
    assert job is not None and job.part_id is None  # jobs survive, unlinked
    # Artifacts are shared by content and stay.
    assert db.scalar(sa.select(sa.func.count()).select_from(Artifact)) > 0


def test_referenced_artifact_cannot_be_deleted(db: Session) -> None:
    ids = _workflow(db)
    db.commit()
    digest = crud.get_plan(db, plan_id=ids["plan"]).plan_digest
    with pytest.raises(sa.exc.IntegrityError):
        db.execute(sa.delete(Artifact).where(Artifact.digest == digest))
        db.flush()
