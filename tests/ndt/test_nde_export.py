"""Open NDE 4.3.0 export of a scan directory, read back with plain h5py + json.

The scan directory is synthetic but physical: a 7 mm CFRP plate (one delamination), tilted in
the base frame, scanned in three raster lines with A-scans every ~3 mm of travel (jittered,
denser at each line end, so some cells get two shots), synthesised by ``sim.ndt`` behind a
10 mm water delay line, and the C-scans made from them by the reconstruction's own gates and
binning. The reading side below uses only h5py, json and numpy.
"""

from __future__ import annotations

import json
import re
import zipfile
from dataclasses import fields
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import h5py
import jsonschema
import numpy as np
import pytest
from typer.testing import CliRunner

from backend.cli.export import app as export_app
from backend.core.errors import InvalidInputError
from backend.core.transforms import so3_exp
from backend.ndt import (
    GateSettings,
    NdeExportError,
    NdeSpecimen,
    NdtError,
    cscan_grid,
    export_nde,
)
from backend.reconstruction import (
    UtGateConfig,
    fit_surface_frame,
    gate_scan,
    grid_geometry,
    ut_cscans,
)
from sim.ndt import synthesize_ascans
from sim.structure import DefectKind
from tests.ndt.structures import RectDefect, flat_cfrp

SCHEMAS = Path(__file__).resolve().parents[2] / "docs" / "schemas" / "nde-4.3.0"
FS = 100e6
THICKNESS = 0.007
DELAY = 0.010
CELL = 0.002
GROUP = "/Public/Groups/0/Datasets"


def make_scan_dir(d: Path, *, seed: int = 0) -> dict[str, Any]:
    """Write ``ascans.npz``, the C-scan and friction maps and summary.json into ``d``."""
    rng = np.random.default_rng(seed)
    xy = []
    for line, y in enumerate((0.0, 0.02, 0.04)):
        x = np.arange(0.0, 0.09, 0.003) + rng.uniform(-5e-4, 5e-4, 30)
        x = np.concatenate([x, x[-1] + [0.0008, 0.0016]])  # slowing down at the line end
        x = x if line % 2 == 0 else x[::-1]
        xy.append(np.column_stack([x, y + rng.uniform(-3e-4, 3e-4, x.size)]))
    p_plate = np.vstack(xy)
    m = p_plate.shape[0]
    defect = RectDefect(0.03, 0.06, 0.015, 0.03, 0.003, DefectKind.delamination)
    film = 3e-4 + 1e-4 * np.sin(p_plate[:, 0] / 0.01)
    samples = synthesize_ascans(
        flat_cfrp(p_plate, [defect], THICKNESS),
        DELAY + film,
        frequency_hz=5e6,
        sample_rate_hz=FS,
        duration_s=25e-6,
        rng=rng,
    ).astype(np.float32)
    R = so3_exp(np.array([0.2, -0.3, 0.9]))
    T = np.tile(np.eye(4), (m, 1, 1))
    T[:, :3, :3] = R @ np.diag([1.0, -1.0, -1.0])  # tool z into the plate
    T[:, :3, 3] = np.column_stack([p_plate, np.zeros(m)]) @ R.T + [0.6, -0.2, 0.3]
    np.savez_compressed(
        d / "ascans.npz",
        samples=samples,
        T_base_tcp=T,
        t=np.arange(m) * 0.1,
        waypoint=np.arange(m) // 4,
        segment=np.repeat([0, 1, 2], m // 3),
        sample_rate_hz=np.asarray(FS),
        frequency_hz=np.asarray(5e6),
    )
    pos = T[:, :3, 3]
    frame = fit_surface_frame(pos, T[:, :3, 0], -T[:, :3, 2].mean(axis=0))
    origin, shape = grid_geometry(frame.to_2d(pos), CELL, margin_m=0.0125)
    ut, gates = gate_scan(samples, FS)
    maps = {
        f"cscan_{layer.kind}": (layer.grid, layer.unit)
        for layer in ut_cscans(ut, pos, frame, cell_m=CELL, origin_m=origin, shape=shape)
    }
    mu = 0.2 + 0.02 * rng.standard_normal(m)
    maps["friction"] = (cscan_grid(frame.to_2d(pos), mu, CELL, origin_m=origin, shape=shape), "1")
    for name, (g, unit) in maps.items():
        np.savez_compressed(
            d / f"{name}.npz",
            image=g.image,
            count=g.count,
            origin_m=g.origin_m,
            cell_m=np.asarray(g.cell_m),
            T_base_map=frame.T_base_map,
            unit=np.asarray(unit),
            gain_db=np.asarray(gates.gain_db),
        )
    (d / "summary.json").write_text(json.dumps({"n_ascans": m, "scene": "synthetic"}))
    return {
        "samples": samples,
        "T": T,
        "ut": ut,
        "T_base_map": frame.T_base_map,
        "gain_db": gates.gain_db,
    }


@pytest.fixture(scope="module")
def scan(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    d = tmp_path_factory.mktemp("scan")
    return d, make_scan_dir(d)


@pytest.fixture(scope="module")
def nde(scan: tuple[Path, dict[str, Any]], tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("nde") / "scan.nde"
    export_nde(scan[0], out, created=datetime(2026, 5, 4, 12, 0, tzinfo=UTC))
    return out


# -- the reading side: h5py + json only --------------------------------------------------


def read_json(f: h5py.File, name: str) -> Any:
    raw = f[name][()]
    return json.loads(raw.decode("utf-8") if isinstance(raw, bytes) else raw)


def npz(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def nde_validator(name: str) -> Any:
    """A draft-04 validator of ``{name}-Schema-4.3.0.json`` whose ``$ref`` are plain JSON
    pointers into the schema.

    The format's schemas use no ``id`` keyword, but name a property ``id`` on ``$ref`` paths
    through ``items``; ``referencing``'s draft-04 ``id`` handling takes those property maps for
    schemas and fails (AttributeError: 'dict' object has no attribute 'startswith'). A
    meta-schema id it does not know selects its opaque specification, which resolves pointers
    without looking for ids; the keywords are draft-04's.
    """
    base = jsonschema.Draft4Validator
    cls = jsonschema.validators.create(
        meta_schema={**base.META_SCHEMA, "id": "urn:hullscan:draft-04-pointer-refs"},
        validators=base.VALIDATORS,
        type_checker=base.TYPE_CHECKER,
        format_checker=base.FORMAT_CHECKER,
        id_of=lambda s: s.get("id") if isinstance(s, dict) else None,
        applicable_validators=base._APPLICABLE_VALIDATORS,
    )
    schema = json.loads((SCHEMAS / f"{name}-Schema-4.3.0.json").read_text())
    base.check_schema(schema)
    return cls(schema, format_checker=FORMATS)


FORMATS = jsonschema.FormatChecker()
RFC3339 = re.compile(r"\d{4}-\d{2}-\d{2}[Tt]\d{2}:\d{2}:\d{2}(\.\d+)?([Zz]|[+-]\d{2}:\d{2})")


@FORMATS.checks("date-time", raises=ValueError)
def _date_time(value: object) -> bool:
    """RFC 3339 date-time (jsonschema checks it only with rfc3339-validator installed)."""
    if not isinstance(value, str):
        return True
    if not RFC3339.fullmatch(value):
        raise ValueError(f"{value!r} is not an RFC 3339 date-time")
    datetime.fromisoformat(value.upper().replace("Z", "+00:00"))
    return True


def test_properties_and_setup_validate_against_the_4_3_0_schemas(nde: Path) -> None:
    with h5py.File(nde, "r") as f:
        assert f["Properties"].dtype.kind == "S" and f["Public/Setup"].dtype.kind == "S"
        assert h5py.check_string_dtype(f["Properties"].dtype).encoding == "utf-8"
        props, setup = read_json(f, "Properties"), read_json(f, "Public/Setup")
    for doc, name in ((props, "Properties"), (setup, "Setup")):
        nde_validator(name).validate(doc)
    assert props["file"]["formatVersion"] == "4.3.0" and props["methods"] == ["UT"]
    assert datetime.fromisoformat(props["file"]["creationDate"]).tzinfo is not None
    # The validators are not vacuous: what the format forbids is refused.
    bad_props = {**props, "methods": ["TAP"]}
    bad_setup = json.loads(json.dumps(setup))
    bad_setup["groups"][0]["datasets"][0]["dataValue"]["unit"] = "Volt"
    bad_date = json.loads(json.dumps(props))
    bad_date["file"]["creationDate"] = "4 May 2026"
    for doc, name in ((bad_props, "Properties"), (bad_date, "Properties"), (bad_setup, "Setup")):
        assert not nde_validator(name).is_valid(doc)


def test_every_setup_dataset_is_in_the_file_with_its_dimensions(nde: Path) -> None:
    with h5py.File(nde, "r") as f:
        setup = read_json(f, "Public/Setup")
        datasets = setup["groups"][0]["datasets"]
        classes = [d["dataClass"] for d in datasets]
        assert classes[:2] == ["AScanAmplitude", "AScanStatus"]
        assert classes.count("CScanPeak") == 2 and classes.count("CScanTime") == 1
        for d in datasets:
            assert d["path"] == f"{GROUP}/{d['id']}-{d['dataClass']}"
            assert f[d["path"]].shape == tuple(dim["quantity"] for dim in d["dimensions"])
        assert "Private" in f and all(k in ("Properties", "Public", "Private") for k in f)


def _cell_of(p_base: np.ndarray, T_base_map: np.ndarray, dims: list[dict[str, Any]]) -> np.ndarray:
    """(M, 2) (u, v) cell of base-frame points, from the Setup's U and V axes alone."""
    p2 = (p_base - T_base_map[:3, 3]) @ T_base_map[:3, :2]
    off = np.array([dims[0]["offset"], dims[1]["offset"]])
    res = np.array([dims[0]["resolution"], dims[1]["resolution"]])
    return np.floor((p2 - off) / res + 1e-9).astype(int)


def test_ascans_come_back_on_the_grid_each_in_the_cell_below_its_probe(
    scan: tuple[Path, dict[str, Any]], nde: Path
) -> None:
    d, truth = scan
    src = npz(d / "ascans.npz")
    samples = src["samples"]
    with h5py.File(nde, "r") as f:
        setup = read_json(f, "Public/Setup")
        dims = setup["groups"][0]["datasets"][0]["dimensions"]
        grid = f[f"{GROUP}/0-AScanAmplitude"][()]
        status = f[f"{GROUP}/1-AScanStatus"][()]
        hidden_index = f["Private/hullscan/ascans/hidden_index"][()]
        hidden = f["Private/hullscan/ascans/hidden_samples"][()]
        T_base_map = f["Private/hullscan/map/T_base_map"][()]
        poses = f["Private/hullscan/ascans/T_base_tcp"][()]
    np.testing.assert_array_equal(T_base_map, truth["T_base_map"])
    np.testing.assert_array_equal(poses, src["T_base_tcp"])
    assert dims[2] == {"axis": "Ultrasound", "offset": 0.0, "quantity": 2500, "resolution": 1e-8}
    cells = _cell_of(src["T_base_tcp"][:, :3, 3], T_base_map, dims)
    # Expected Paintbrush grid: each cell shows the last A-scan fired into it.
    expected = {}
    for i, (u, v) in enumerate(map(tuple, cells)):
        expected[(u, v)] = i
    assert len(expected) < len(samples)  # the line ends put two shots in some cells
    filled = np.zeros(status.shape, dtype=bool)
    for (u, v), i in expected.items():
        np.testing.assert_array_equal(grid[u, v], samples[i])
        filled[u, v] = True
    np.testing.assert_array_equal(status, filled.astype(np.uint8))
    assert not grid[~filled].any()  # no data: zeros, status 0
    # The rest are kept, exactly, under /Private: every A-scan of the scan is in the file.
    assert sorted([*expected.values(), *hidden_index.tolist()]) == list(range(len(samples)))
    np.testing.assert_array_equal(hidden, samples[hidden_index])
    # The A-scan grid is the C-scans' grid: a cell holding an A-scan lies under a probe face
    # (the filled C-scan paints each A-scan over the 25 mm face, so it covers more cells).
    amp_count = npz(d / "cscan_amplitude.npz")["count"]
    assert np.all(amp_count.T[filled] > 0)
    assert (amp_count > 0).sum() > 2 * filled.sum()


def test_cscans_come_back_exactly_with_their_status(
    scan: tuple[Path, dict[str, Any]], nde: Path
) -> None:
    d, _truth = scan
    with h5py.File(nde, "r") as f:
        setup = read_json(f, "Public/Setup")
        by_name = {ds["name"]: ds for ds in setup["groups"][0]["datasets"]}
        for layer, cls in (
            ("amplitude", "CScanPeak"),
            ("backwall", "CScanPeak"),
            ("tof", "CScanTime"),
        ):
            src = npz(d / f"cscan_{layer}.npz")
            ds = by_name[f"C-scan {layer}"]
            st = by_name[f"C-scan {layer} status"]
            assert ds["dataClass"] == cls and st["dataClass"] == "CScanStatus"
            got = f[ds["path"]][()]
            # NaN = not measured, as there; peaks on the A-scans' raw scale, not % FSH
            want = src["image"].T
            if layer != "tof":
                want = want / (100.0 * 10.0 ** (float(src["gain_db"]) / 20.0))
            np.testing.assert_allclose(got, want, rtol=1e-12, equal_nan=True)
            np.testing.assert_array_equal(f[st["path"]][()], (src["count"].T > 0).astype(np.uint8))
            u, v = ds["dimensions"]
            assert (u["offset"], v["offset"]) == tuple(src["origin_m"])
            assert u["resolution"] == v["resolution"] == float(src["cell_m"])
        for name in ("cscan_offset", "friction"):
            src = npz(d / f"{name}.npz")
            np.testing.assert_array_equal(
                f[f"Private/hullscan/maps/{name}/image"][()], src["image"].T
            )
        assert read_json(f, "Private/hullscan/summary") == json.loads(
            (d / "summary.json").read_text()
        )


def test_setup_describes_the_probe_gates_and_plate_of_the_scan(
    scan: tuple[Path, dict[str, Any]], nde: Path
) -> None:
    _d, truth = scan
    with h5py.File(nde, "r") as f:
        setup = read_json(f, "Public/Setup")
    processes = setup["groups"][0]["processes"]
    ut = processes[0]["ultrasonicConventional"]
    assert ut["digitizingFrequency"] == FS and ut["velocity"] == 2950.0
    assert ut["wedgeDelay"] == pytest.approx(2 * DELAY / 1480.0)
    probe = setup["probes"][0]["conventionalRectangular"]
    assert probe["centralFrequency"] == 5e6
    assert (probe["length"], probe["width"]) == (0.025, 0.025)  # backend/robot/tools/cw_probe.yaml
    mount = setup["wedges"][0]["angleBeamWedge"]["mountingLocations"][0]
    assert mount["wedgeAngle"] == 0.0 and setup["wedges"][0]["model"] == "Contact"
    # The gates sit where the reconstruction's gates sat on these A-scans.
    gates = {g["id"]: g for g in processes[1]["ultrasonicGates"]}
    bw = float(np.nanmedian(truth["ut"].backwall_s))
    guard = UtGateConfig().guard_s
    assert gates[1]["start"] == guard and gates[1]["length"] == pytest.approx(
        bw - 2 * guard, abs=1e-12
    )
    assert gates[3]["length"] == pytest.approx(bw, abs=1e-12)
    assert all(g["synchronization"].get("gateId") == 0 for g in list(gates.values())[1:])
    # ... and the plate thickness measured from the back wall is the laminate's.
    plate = setup["specimens"][0]["plateGeometry"]
    assert plate["thickness"] == pytest.approx(THICKNESS, abs=0.1e-3)
    assert plate["material"]["longitudinalWave"]["nominalVelocity"] == 2950.0
    outputs = processes[1]["outputs"]
    assert {o["parameters"]["gateId"] for o in outputs} == {1, 2, 3}


def test_gate_settings_are_the_reconstructions() -> None:
    ours, theirs = GateSettings(), UtGateConfig()
    for f in fields(ours):
        assert getattr(ours, f.name) == getattr(theirs, f.name)


def test_a_given_specimen_is_written_as_given(
    scan: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    part = NdeSpecimen(name="GFRP", velocity_m_s=2700.0, thickness_m=0.0071)
    res = export_nde(scan[0], tmp_path / "g.nde", part=part)
    plate = res.setup["specimens"][0]["plateGeometry"]
    assert plate["thickness"] == 0.0071 and plate["material"]["name"] == "GFRP"
    assert res.n_ascans == len(scan[1]["samples"]) and res.n_shown < res.n_ascans


def _copy(src: Path, dst: Path, skip: tuple[str, ...] = ()) -> Path:
    dst.mkdir()
    for p in src.iterdir():
        if p.name not in skip:
            (dst / p.name).write_bytes(p.read_bytes())
    return dst


def test_bad_scan_directories_are_clear_errors(
    scan: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    d = scan[0]
    out = tmp_path / "x.nde"
    cases: list[tuple[Path, str]] = [
        (tmp_path / "nowhere", "does not exist"),
        (_copy(d, tmp_path / "no_ut", skip=("ascans.npz",)), r"has no A-scans \(ascans.npz\)"),
        (_copy(d, tmp_path / "no_tof", skip=("cscan_tof.npz",)), "lacks cscan_tof.npz"),
    ]
    src = npz(d / "ascans.npz")
    for name, change, message in (
        (
            "empty",
            {"samples": src["samples"][:0], "T_base_tcp": src["T_base_tcp"][:0]},
            "no A-scans",
        ),
        ("poses", {"T_base_tcp": src["T_base_tcp"][:-1]}, r"T_base_tcp must be \(\d+, 4, 4\)"),
        ("rows", {"t": src["t"][:-2]}, r"t must be \(\d+,\)"),
    ):
        bad = _copy(d, tmp_path / name)
        np.savez(bad / "ascans.npz", **{**src, **change})
        cases.append((bad, message))
    grid = _copy(d, tmp_path / "grid")
    amp = npz(d / "cscan_amplitude.npz")
    np.savez(
        grid / "cscan_amplitude.npz",
        **{**amp, "image": amp["image"][:-1], "count": amp["count"][:-1]},
    )
    cases.append((grid, "not on one grid"))
    corrupt = _copy(d, tmp_path / "corrupt")
    (corrupt / "cscan_backwall.npz").write_bytes(b"not a zip")
    cases.append((corrupt, "cscan_backwall.npz: not a readable .npz"))
    for path, message in cases:
        with pytest.raises(NdeExportError, match=message) as exc:
            export_nde(path, out)
        assert isinstance(exc.value, NdtError) and isinstance(exc.value, InvalidInputError)
        assert not out.exists() and not (tmp_path / ".x.nde.tmp").exists()
    assert zipfile.is_zipfile(d / "ascans.npz")


def test_cli_writes_the_file_and_refuses_bad_input_with_exit_2(
    scan: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    runner = CliRunner()
    out = tmp_path / "cli.nde"
    r = runner.invoke(export_app, ["nde", "--scan", str(scan[0]), "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "A-scans" in r.output and "thickness 7.0" in r.output
    with h5py.File(out, "r") as f:
        assert read_json(f, "Properties")["methods"] == ["UT"]
    bad = runner.invoke(export_app, ["nde", "--scan", str(tmp_path / "none"), "--out", str(out)])
    assert bad.exit_code == 2
    lines = [ln for ln in bad.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "does not exist" in lines[0]
    neg = runner.invoke(
        export_app, ["nde", "--scan", str(scan[0]), "--out", str(out), "--velocity", "-1"]
    )
    assert neg.exit_code == 2 and "must be > 0" in neg.output


def test_api_download_of_a_scan_job_s_files(
    scan: tuple[Path, dict[str, Any]], db_url: str, tmp_path: Path
) -> None:
    from fastapi.testclient import TestClient

    from backend.api import create_app
    from backend.api.deps import ReadAuth
    from backend.api.routes import exports
    from backend.core.settings import Settings
    from backend.db import Job, JobState, crud
    from backend.db.migrate import upgrade

    upgrade(db_url)
    settings = Settings(data_dir=tmp_path / "data", database_url=db_url, auth_tokens=["s3cret"])
    app = create_app(settings, start_jobs=False)
    app.include_router(exports.router, prefix="/api/v1", dependencies=[ReadAuth])
    with TestClient(app) as client:
        services = client.app.state.services  # type: ignore[attr-defined]
        with services.session_factory() as s:
            digests = {}
            for p in scan[0].iterdir():
                info = services.store.put_file(p)
                crud.register_artifact(s, info=info, original_name=p.name)
                digests[p.name] = info.digest
            job = Job(kind="scan", state=JobState.succeeded, result={"artifacts": digests})
            bare = Job(kind="scan", state=JobState.failed, result=None)
            s.add_all([job, bare])
            s.flush()
            done = crud.create_scan(s, job_id=job.id, state="completed")
            aborted = crud.create_scan(s, job_id=bare.id, state="aborted")
            s.commit()
            done_id, aborted_id = done.id, aborted.id
        url = f"/api/v1/scans/{done_id}/export.nde"
        assert client.get(url).status_code == 401
        client.headers["Authorization"] = "Bearer s3cret"
        r = client.get(url)
        assert r.status_code == 200, r.text
        assert (
            "attachment" in r.headers["content-disposition"]
            and ".nde" in r.headers["content-disposition"]
        )
        (tmp_path / "got.nde").write_bytes(r.content)
        with h5py.File(tmp_path / "got.nde", "r") as f:
            got = f[f"{GROUP}/2-CScanPeak"][()]
        amp = npz(scan[0] / "cscan_amplitude.npz")
        raw = amp["image"].T / (100.0 * 10.0 ** (float(amp["gain_db"]) / 20.0))
        np.testing.assert_allclose(got, raw, rtol=1e-12, equal_nan=True)
        r = client.get(f"/api/v1/scans/{aborted_id}/export.nde")
        assert r.status_code == 404 and "no stored A-scans" in r.json()["detail"]
        assert (
            client.get("/api/v1/scans/0123456789abcdef0123456789abcdef/export.nde").status_code
            == 404
        )
