"""Gate sets on simulated A-scans: % FSH calibration, depth and thickness, bad gates."""

from __future__ import annotations

import numpy as np
import pytest

from backend.ndt import (
    Gate,
    GateSet,
    NdtError,
    calibrated_gain_db,
    gain_to_fsh,
    material,
    read_ascans,
)
from sim.ndt import SimUltrasonicProbe, UtProbeConfig
from sim.structure import CFRP, DefectKind
from tests.ndt.structures import RectDefect, flat_cfrp

DEFECT = RectDefect(0.010, 0.030, 0.0, 0.012, 0.003, DefectKind.delamination)
THICK = 0.007


@pytest.fixture(scope="module")
def scans() -> tuple[np.ndarray, np.ndarray, float]:
    rng = np.random.default_rng(2)

    def query(points_base: np.ndarray):  # type: ignore[no-untyped-def]
        x, y = points_base[:, 0], points_base[:, 1]
        film = 0.3e-3 + 0.2e-3 * np.sin(x / 0.011) * np.cos(y / 0.013)
        return flat_cfrp(points_base[:, :2], [DEFECT], THICK), film

    probe = SimUltrasonicProbe(lambda: np.eye(4), query, rng=rng, config=UtProbeConfig())
    xy = np.column_stack([np.arange(0.0, 0.08, 0.001), np.full(80, 0.006)])
    T = np.tile(np.eye(4), (len(xy), 1, 1))
    T[:, :2, 3] = xy
    return probe.fire_at(T), xy, probe.config.sample_rate_hz


def test_calibration_depth_and_thickness_against_the_laminate(
    scans: tuple[np.ndarray, np.ndarray, float],
) -> None:
    x, xy, fs = scans
    r, gs = read_ascans(x, fs, velocity_m_s=material("cfrp").velocity_m_s)
    assert material("CFRP").velocity_m_s == CFRP.velocity_m_s  # the table is the laminate's
    assert gs.reference == "backwall" and gs.gain_db is not None
    assert np.nanmedian(r.backwall_fsh) == pytest.approx(80.0, rel=1e-9)
    assert gain_to_fsh(gs.reference_amplitude, gs.gain_db) == pytest.approx(80.0)
    # The beam (3 mm radius) sees the defect from 3 mm outside its edge.
    over = (xy[:, 0] > DEFECT.x0 + 0.004) & (xy[:, 0] < DEFECT.x1 - 0.004)
    away = (xy[:, 0] < DEFECT.x0 - 0.004) | (xy[:, 0] > DEFECT.x1 + 0.004)
    err_d = np.abs(r.thickness_m[over] - DEFECT.depth_m)
    err_t = np.abs(r.thickness_m[away] - THICK)
    print(f"depth err max {err_d.max() * 1e3:.4f} mm, thickness err max {err_t.max() * 1e3:.4f} mm")
    assert err_d.max() < 0.02e-3 and err_t.max() < 0.03e-3
    assert np.all(r.defect_fsh[over] > 7 * gs.defect.threshold)  # type: ignore[union-attr]
    assert np.all(r.defect_fsh[away] < 0.5 * gs.defect.threshold)  # type: ignore[union-attr]
    # The recorded set regates to the same values.
    r2, gs2 = read_ascans(x, fs, GateSet.from_dict(gs.to_dict()), velocity_m_s=2950.0)
    assert gs2 == gs
    np.testing.assert_array_equal(r2.thickness_m, r.thickness_m)


def test_new_gates_change_the_maps_without_rescanning(
    scans: tuple[np.ndarray, np.ndarray, float],
) -> None:
    x, xy, fs = scans
    _, auto = read_ascans(x, fs, velocity_m_s=2950.0)
    # A thickness gate ending before the back wall (4.75 us) keeps only the delamination.
    short = auto.with_gates(thickness=Gate(0.6e-6, 3.0e-6, 40.0))
    r, gs = read_ascans(x, fs, short, velocity_m_s=2950.0)
    assert gs.thickness == Gate(0.6e-6, 3.0e-6, 40.0)
    over = (xy[:, 0] > DEFECT.x0 + 0.004) & (xy[:, 0] < DEFECT.x1 - 0.004)
    away = (xy[:, 0] < DEFECT.x0 - 0.004) | (xy[:, 0] > DEFECT.x1 + 0.004)
    assert np.all(np.abs(r.thickness_m[over] - 0.003) < 0.02e-3)
    assert np.all(np.isnan(r.thickness_m[away]))
    # A front-wall reference and +6 dB of gain double the screen heights.
    r_fw, g_fw = read_ascans(x, fs, GateSet(reference="frontwall"), velocity_m_s=2950.0)
    assert g_fw.gain_db < auto.gain_db  # type: ignore[operator]
    r6, _ = read_ascans(x, fs, GateSet(gain_db=g_fw.gain_db + 6.0), velocity_m_s=2950.0)  # type: ignore[operator]
    np.testing.assert_allclose(r6.backwall_fsh, r_fw.backwall_fsh * 10**0.3, rtol=1e-9)


def test_bad_gates_and_materials_are_refused_clearly(
    scans: tuple[np.ndarray, np.ndarray, float],
) -> None:
    x, _, fs = scans
    with pytest.raises(NdtError, match=r"gate 'defect' .* outside the A-scan window; allowed"):
        read_ascans(x, fs, GateSet(defect=Gate(1e-6, 40e-6)), velocity_m_s=2950.0)
    with pytest.raises(NdtError, match=r"gate 'interface' .* outside the A-scan window"):
        read_ascans(x, fs, GateSet(interface=Gate(-1e-6, 5e-6, 0.5)), velocity_m_s=2950.0)
    with pytest.raises(NdtError, match="width > 0"):
        read_ascans(x, fs, GateSet(thickness=Gate(1e-6, 0.0, 40.0)), velocity_m_s=2950.0)
    with pytest.raises(NdtError, match="backwall gate reads the largest echo"):
        read_ascans(x, fs, GateSet(backwall=Gate(1e-6, 5e-6, 10.0)), velocity_m_s=2950.0)
    with pytest.raises(
        NdtError, match=r"unknown material 'Unobtainium'; known materials: CFRP, GFRP"
    ):
        material("Unobtainium")
    with pytest.raises(NdtError, match="unknown gate-set keys"):
        GateSet.from_dict({"gain": 3})
    with pytest.raises(NdtError, match="reference amplitude must be"):
        calibrated_gain_db(0.0)
    with pytest.raises(NdtError, match="needs reference_amplitude"):
        read_ascans(x, fs, GateSet(reference="reflector"), velocity_m_s=2950.0)
