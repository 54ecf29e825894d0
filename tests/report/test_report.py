"""The inspection report of a scan and of a session: every section filled from the files,
the numbers the files hold, gaps against exact ground truth, escaping, the CLI and the API."""

from __future__ import annotations

import json
import re
import shutil
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import trimesh
from typer.testing import CliRunner

from backend.reconstruction import Twin, colour_twin
from backend.report import (
    ReportError,
    ReportMeta,
    StationScan,
    render_twin,
    scan_report,
    session_report,
)
from backend.report.scan_report import _holes

SECTIONS = (
    "identification",
    "procedure",
    "equipment",
    "coverage",
    "maps",
    "indications",
    "twin",
    "files",
)


def sections(html: str) -> dict[str, str]:
    found = re.findall(r'<section id="([^"]+)" data-section="[^"]+">(.*?)</section>', html, re.S)
    return dict(found)


def test_every_section_is_filled_from_the_scan(scan_dir: Path) -> None:
    meta = ReportMeta(
        part_name="Plate 7",
        qr_payloads=("hullscan:cfrp:P7",),
        operator="Ada",
        procedure="UT-CFRP-3",
    )
    html = scan_report(scan_dir, meta)
    got = sections(html)
    assert tuple(got) == SECTIONS
    for key, body in got.items():
        text = re.sub(r"<[^>]+>", "", body).strip()
        assert len(text) > 20, key
    ident = got["identification"]
    assert "Plate 7" in ident and "hullscan:cfrp:P7" in ident and "Ada" in ident
    assert "UT-CFRP-3" in got["procedure"]
    gates = json.loads((scan_dir / "gates.json").read_text())
    assert f"{gates['gain_db']:.1f} dB" in got["equipment"]
    assert f"{gates['velocity_m_s']:.0f} m/s" in got["equipment"] and "CFRP" in got["equipment"]
    for name in ("interface", "defect", "thickness", "backwall"):
        assert (
            f'<td>{name}</td><td class="num">{gates[name]["start_s"] * 1e6:.2f}</td>'
            in got["equipment"]
        )
    # one figure per map PNG, each captioned with its fixed scale
    pngs = sorted(scan_dir.glob("*.png"))
    assert got["maps"].count("<img ") == len(pngs) >= 7
    assert "scale 0–15 mm" in got["maps"] and "scale 0–100 % FSH" in got["maps"]
    assert got["twin"].count("<img ") == 1
    # every file with its SHA-256
    import hashlib

    for f in scan_dir.iterdir():
        assert hashlib.sha256(f.read_bytes()).hexdigest() in got["files"], f.name
    assert "<script" not in html


def test_indications_and_coverage_are_the_files_numbers(scan_dir: Path) -> None:
    got = sections(scan_report(scan_dir))
    doc = json.loads((scan_dir / "indications.json").read_text())
    rows = re.findall(r"<tr><td>(\d+)</td><td>(\w+)</td>(.*?)</tr>", got["indications"])
    assert len(rows) == len(doc["indications"]) >= 1
    for (i, kind, rest), ind in zip(rows, doc["indications"], strict=True):
        assert int(i) == ind["id"] and kind == ind["map"]
        assert f"{ind['remaining_thickness_m'] * 1e3:.2f}" in rest
        assert f"{ind['area_m2'] * 1e4:.1f}" in rest
        assert ", ".join(f"{c * 1e3:.1f}" for c in ind["p"]) in rest
    summary = json.loads((scan_dir / "summary.json").read_text())
    cov = got["coverage"]
    assert f"{summary['waypoints_reached']} of {summary['n_waypoints']}" in cov
    with np.load(scan_dir / "cscan_amplitude.npz") as z:
        area = float((z["count"] > 0).sum() * float(z["cell_m"]) ** 2)
    assert f"{area:.4f} m²" in cov
    # the missing items are said to be missing, not guessed
    ident = got["identification"]
    assert ident.count("not recorded") >= 4 and "summary.json written" in ident


def test_gaps_are_the_unscanned_cells_enclosed_by_scanned_ones() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        h, w = rng.integers(30, 80, 2)
        scanned = np.ones((h, w), bool)
        scanned[:, : rng.integers(1, 5)] = False  # an unscanned border strip: not a gap
        truth = []
        for _k in range(rng.integers(0, 4)):
            r, c = rng.integers(8, h - 8), rng.integers(8, w - 8)
            a, b = rng.integers(1, 4, 2)
            if not scanned[r - 1 : r + a + 1, c - 1 : c + b + 1].all():
                continue  # keep the holes apart
            scanned[r : r + a, c : c + b] = False
            truth.append(int(a * b))
        cells, n, holes = _holes(scanned)
        assert n == len(truth) and cells == sum(truth)
        assert sorted(a for a, _, _ in holes) == sorted(truth)


def test_the_twin_view_fills_the_frame_with_the_twin_s_colours() -> None:
    plane = trimesh.creation.box(extents=[0.2, 0.2, 1e-4])
    v = np.asarray(plane.vertices)
    top = trimesh.Trimesh(v, np.asarray(plane.faces), process=False)
    layers = {"scanned": (v[:, 0] > 0).astype(float)}
    colour_twin(top, layers, "scanned")
    img = render_twin(Twin(top, layers), width_px=300, height_px=300, tilt_deg=0.0, margin_px=20)
    drawn = np.any(img < 250, axis=2)
    assert drawn.mean() == pytest.approx(260 * 260 / 300**2, abs=0.02)
    magenta = (img[..., 0] > 150) & (img[..., 1] < 80) & (img[..., 2] > 150)
    green = (img[..., 1] > img[..., 0] + 40) & (img[..., 1] > img[..., 2] + 20)
    assert magenta.sum() > 0.2 * drawn.sum() and green.sum() > 0.2 * drawn.sum()


def test_text_from_rows_is_shown_not_run(scan_dir: Path) -> None:
    meta = ReportMeta(
        part_name='<script>alert("x")</script>', operator="<img src=x onerror=alert(1)>"
    )
    html = scan_report(scan_dir, meta)
    assert "<script>" not in html and "<img src=x" not in html
    assert "&lt;script&gt;alert(&quot;x&quot;)&lt;/script&gt;" in html


def test_bad_scan_directories_are_clear_errors(scan_dir: Path, tmp_path: Path) -> None:
    with pytest.raises(ReportError, match="does not exist"):
        scan_report(tmp_path / "none")
    with pytest.raises(ReportError, match=r"no summary\.json"):
        scan_report(tmp_path)
    bad = tmp_path / "bad"
    shutil.copytree(scan_dir, bad)
    (bad / "gates.json").write_text("{not json")
    with pytest.raises(ReportError, match=r"gates\.json is not a JSON document"):
        scan_report(bad)
    (bad / "gates.json").unlink()
    (bad / "cscan_amplitude.npz").write_bytes(b"PK not a zip")
    with pytest.raises(ReportError, match=r"cscan_amplitude\.npz is not a map file"):
        scan_report(bad)
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "summary.json").write_text("{}")
    with pytest.raises(ReportError, match="nothing to report"):
        scan_report(empty)


def test_cli_writes_the_report_and_refuses_bad_input(scan_dir: Path, tmp_path: Path) -> None:
    from backend.cli.main import app

    runner = CliRunner()
    out = tmp_path / "r.html"
    r = runner.invoke(
        app,
        [
            "report",
            "--scan",
            str(scan_dir),
            "--out",
            str(out),
            "--part",
            "P",
            "--qr",
            "Q1",
            "--qr",
            "Q2",
            "--operator",
            "Ada",
        ],
    )
    assert r.exit_code == 0, r.output
    assert "wrote" in r.output and "Q1, Q2" in out.read_text()
    for args, msg in (
        (["--out", str(out)], "exactly one of"),
        (["--scan", str(scan_dir), "--session", "0" * 32, "--out", str(out)], "exactly one of"),
        (["--scan", str(tmp_path / "none"), "--out", str(out)], "does not exist"),
        (["--session", "0" * 32, "--part", "P", "--out", str(out)], "go with --scan"),
        (["--scan", str(scan_dir), "--out", str(tmp_path / "no" / "r.html")], "cannot write"),
    ):
        bad = runner.invoke(app, ["report", *args])
        assert bad.exit_code == 2 and msg in bad.output, (args, bad.output)


def _store_dir(services: Any, s: Any, d: Path) -> dict[str, str]:
    from backend.db import crud

    digests = {}
    for p in d.iterdir():
        info = services.store.put_file(p)
        crud.register_artifact(s, info=info, original_name=p.name)
        digests[p.name] = info.digest
    return digests


def test_api_serves_scan_and_session_reports(scan_dir: Path, db_url: str, tmp_path: Path) -> None:
    from fastapi.testclient import TestClient

    from backend.api import create_app
    from backend.core.settings import Settings
    from backend.db import Job, JobState, crud
    from backend.db.migrate import upgrade

    upgrade(db_url)
    settings = Settings(data_dir=tmp_path / "data", database_url=db_url, auth_tokens=["s3cret"])
    with TestClient(create_app(settings, start_jobs=False)) as client:
        services = client.app.state.services  # type: ignore[attr-defined]
        with services.session_factory() as s:
            part = crud.create_part(s, name="Hull <b>7</b>")
            crud.add_marker(s, part_id=part.id, payload="hullscan:hull:P7")
            insp = crud.create_session(s, part_id=part.id, operator="Grace", notes="port side")
            st0 = crud.create_station(s, session_id=insp.id)
            crud.create_station(s, session_id=insp.id)
            digests = _store_dir(services, s, scan_dir)
            job = Job(kind="scan", state=JobState.succeeded, result={"artifacts": digests})
            s.add(job)
            s.flush()
            scan = crud.create_scan(
                s,
                job_id=job.id,
                state="completed",
                part_id=part.id,
                session_id=insp.id,
                station_id=st0.id,
                started_at=datetime(2026, 12, 20, 9, 30, tzinfo=UTC),
            )
            scan.summary_digest = digests["summary.json"]
            gates = json.loads((scan_dir / "gates.json").read_text()) | {"gain_db": 31.25}
            info = services.store.put_bytes(json.dumps(gates).encode())
            crud.register_artifact(s, info=info, original_name="gates.json")
            s.add(
                Job(
                    kind="regate",
                    state=JobState.succeeded,
                    params={"scan_id": scan.id},
                    result={"artifacts": {"gates.json": info.digest}},
                )
            )
            s.commit()
            scan_id, session_id = scan.id, insp.id
        url = f"/api/v1/scans/{scan_id}/report.html"
        assert client.get(url).status_code == 401
        client.headers["Authorization"] = "Bearer s3cret"
        r = client.get(url)
        assert r.status_code == 200, r.text
        assert r.headers["content-type"].startswith("text/html")
        assert "script-src" not in r.headers["content-security-policy"]
        assert "default-src 'none'" in r.headers["content-security-policy"]
        got = sections(r.text)
        assert tuple(got) == SECTIONS
        ident = got["identification"]
        assert "Hull &lt;b&gt;7&lt;/b&gt;" in ident and "hullscan:hull:P7" in ident
        assert "Grace" in ident and "2026-12-20" in ident and scan_id in ident
        assert "31.2 dB" in got["equipment"]  # the newest regate's gates
        r = client.get(f"/api/v1/sessions/{session_id}/report.html")
        assert r.status_code == 200, r.text
        got = sections(r.text)
        assert {
            "identification",
            "stations",
            "links",
            "hull",
            "station-0-maps",
            "station-1",
        } <= set(got)
        assert "not been stitched" in got["stations"] and "no completed scan" in got["stations"]
        assert "No completed scan" in got["station-1"]
        for missing in ("scans", "sessions"):
            r = client.get(f"/api/v1/{missing}/{'0' * 32}/report.html")
            assert r.status_code == 404, r.text


def test_session_report_places_the_stations_of_the_stitch(scan_dir: Path) -> None:
    T = np.eye(4)
    T[:3, 3] = [1.2345, -0.5, 0.0]
    stitch = {
        "reference": "0",
        "method": "plane",
        "optimiser": "graph",
        "stations": [
            {
                "station": "0",
                "T_ref_base": np.eye(4).tolist(),
                "sigma_t_m": 0.0,
                "sigma_r_rad": 0.0,
            },
            {"station": "1", "T_ref_base": T.tolist(), "sigma_t_m": 0.0012, "sigma_r_rad": 0.0009},
        ],
        "links": [
            {
                "a": "0",
                "b": "1",
                "marker": "hullscan:h:M2",
                "method": "plane",
                "range_m": 0.5,
                "sigma_t_m": 0.0012,
                "sigma_r_rad": 0.0009,
                "ssim": None,
                "in_tree": True,
            }
        ],
        "unlinked": [{"stations": ["2"], "reason": "no code in common"}],
        "notes": [],
    }
    html = session_report(
        ReportMeta(session_id="s1", operator="Ada"),
        [StationScan("0", scan_dir, "a" * 32), StationScan("1", None), StationScan("2", None)],
        stitch=stitch,
    )
    got = sections(html)
    assert "1234, -500, 0" in got["stations"] and "1.2 mm / 0.9 mrad" in got["stations"]
    assert "hullscan:h:M2" in got["links"] and "Unlinked stations 2" in got["links"]
    assert "No hull twin yet" in got["hull"]
    assert {"station-0-coverage", "station-0-maps", "station-0-indications", "station-1"} <= set(
        got
    )
