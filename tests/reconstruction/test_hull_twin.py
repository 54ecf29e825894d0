"""Merging station twins into one hull twin, against an exact synthetic hull side."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from backend.core.transforms import invert_T, so3_exp, transform_points
from backend.formats import StitchDocument, StitchStation
from backend.reconstruction import ReconstructionError
from backend.reconstruction.hull_twin import StationTwin, load_twin, merge_twins
from backend.reconstruction.twin import Twin, distance_to_mesh

RADIUS_M = 3.0  # a cylinder of the side's curvature, axis along x, the robots at y < 0


def _surface(x0: float, x1: float, step: float = 0.004) -> tuple[np.ndarray, np.ndarray]:
    """A grid mesh of the true side in the reference frame: vertices and faces."""
    xs = np.arange(x0, x1 + 1e-9, step)
    zs = np.arange(0.2, 0.8 + 1e-9, step)
    X, Z = np.meshgrid(xs, zs)
    a = (Z - 0.5) / RADIUS_M
    Y = RADIUS_M * (1 - np.cos(a)) + 0.8
    V = np.stack([X.ravel(), Y.ravel(), RADIUS_M * np.sin(a).ravel() + 0.5], axis=1)
    nx, nz = len(xs), len(zs)
    i = (np.arange(nz - 1)[:, None] * nx + np.arange(nx - 1)[None, :]).ravel()
    F = np.concatenate([np.stack([i, i + 1, i + nx + 1], 1), np.stack([i, i + nx + 1, i + nx], 1)])
    return V, F


def _station(name: str, x0: float, x1: float, scanned_to: float, rng: np.random.Generator):
    """A station twin over [x0, x1] (scanned up to ``scanned_to``) in its own base frame."""
    T_ref_base = np.eye(4)
    T_ref_base[:3, :3] = so3_exp(np.array([0.0, 0.0, rng.normal(scale=0.2)]))
    T_ref_base[:3, 3] = [0.5 * (x0 + x1), 0.0, 0.0]
    V, F = _surface(x0, x1)
    V = V + rng.normal(scale=0.0002, size=V.shape)  # 0.2 mm of laser noise
    scanned = (V[:, 0] <= scanned_to).astype(np.float64)
    layers = {"scanned": scanned, "amplitude": np.full(len(V), float(name))}
    mesh = trimesh.Trimesh(transform_points(invert_T(T_ref_base), V), F, process=False)
    return StationTwin(name, Twin(mesh, layers), T_ref_base)


def stitch_doc(stations: list[StationTwin]) -> StitchDocument:
    """A ``stitch.json`` that places ``stations`` where they are, the first the reference."""
    return StitchDocument(
        reference=stations[0].station,
        method="plane",
        optimiser="pose_graph",
        stations=[
            StitchStation(
                station=s.station, T_ref_base=s.T_ref_base.tolist(), sigma_t_m=0.0, sigma_r_rad=0.0
            )
            for s in stations
        ],
        links=[],
        unlinked=[],
    )


def test_three_overlapping_stations_merge_into_one_surface() -> None:
    rng = np.random.default_rng(0)
    stations = [
        _station("0", 0.0, 0.5, 0.5, rng),
        _station("1", 0.4, 0.9, 0.9, rng),  # 0.1 m overlap with 0, scanned by both
        _station("2", 0.85, 1.3, 1.2, rng),  # its last 0.1 m not scanned: a gap
    ]
    hull = merge_twins(stations)
    m = hull.twin.mesh
    V_true, F_true = _surface(0.0, 1.3, step=0.002)
    truth = trimesh.Trimesh(V_true, F_true, process=False)
    scanned = hull.twin.layers["scanned"] > 0.5
    d = distance_to_mesh(np.asarray(m.vertices)[scanned], truth)
    rms = float(np.sqrt(np.mean(d**2)))
    assert rms < 0.00013, rms  # measured 0.11 mm (0.2 mm of noise, smoothed by the mesh)
    # one surface: no second layer in the overlaps
    assert np.percentile(d, 99.9) < 0.0005  # measured 0.36 mm
    station = hull.twin.layers["station"]
    x = np.asarray(m.vertices)[:, 0]
    # each place carries the data of one station, its amplitude that station's
    np.testing.assert_array_equal(hull.twin.layers["amplitude"], station)
    assert set(np.unique(station[(x > 0.41) & (x < 0.49)])) <= {0.0, 1.0}
    # the gap is un-scanned, everything else scanned
    assert not np.any(scanned[x > 1.21]) and np.all(scanned[x < 1.19])
    assert hull.area_m2["total"] == pytest.approx(1.3 * 0.6, rel=0.02)
    assert hull.area_m2["unscanned"] == pytest.approx(0.1 * 0.6, rel=0.1)
    assert hull.overlap_m2 == pytest.approx((0.1 + 0.05) * 0.6, rel=0.1)
    # faces with vertices of two stations (along the seams) count for neither
    per_station = sum(v for k, v in hull.area_m2.items() if k.startswith("station:"))
    assert per_station == pytest.approx(hull.area_m2["scanned"], rel=0.01)


def test_a_twin_survives_export_and_load(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    st = _station("0", 0.0, 0.2, 0.1, rng)
    ply, _ = st.twin.export(tmp_path)
    back = load_twin(ply)
    np.testing.assert_allclose(back.mesh.vertices, st.twin.mesh.vertices, atol=1e-6)  # float32
    np.testing.assert_array_equal(back.layers["scanned"], st.twin.layers["scanned"])


def test_bad_input_is_named(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    st = _station("0", 0.0, 0.2, 0.2, rng)
    with pytest.raises(ReconstructionError, match="no station"):
        merge_twins([])
    with pytest.raises(ReconstructionError, match="twice"):
        merge_twins([st, st])
    plain = tmp_path / "plain.ply"
    plain.write_bytes(bytes(st.twin.mesh.export(file_type="ply")))
    with pytest.raises(ReconstructionError, match="scanned"):
        load_twin(plain)


def test_the_cli_merges_scan_folders_by_stitch_json(tmp_path: Path) -> None:
    import json

    from typer.testing import CliRunner

    from backend.cli.main import app

    rng = np.random.default_rng(3)
    stations = [_station("0", 0.0, 0.3, 0.3, rng), _station("1", 0.25, 0.55, 0.55, rng)]
    doc = stitch_doc(stations)
    (tmp_path / "stitch.json").write_text(doc.model_dump_json())
    args = ["hull-twin", "--stitch", str(tmp_path / "stitch.json"), "--out", str(tmp_path / "h")]
    for s in stations:
        s.twin.export(tmp_path / f"scan{s.station}")
        args += ["--scan", f"{s.station}={tmp_path / f'scan{s.station}'}"]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    summary = json.loads((tmp_path / "h" / "hull_twin.json").read_text())
    assert summary["stations"] == ["0", "1"]
    assert summary["area_m2"]["scanned"] == pytest.approx(0.55 * 0.6, rel=0.03)
    assert (tmp_path / "h" / "hull_twin.glb").is_file()
    bad = CliRunner().invoke(app, [*args[:5], "--scan", f"7={tmp_path / 'scan0'}"])
    assert bad.exit_code == 2 and "station '7' is not placed" in bad.output
