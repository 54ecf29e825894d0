"""The tap-tester model: contact time (Eq. 6.1) and its calibration, signals, the sensor."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from backend.hardware import TapRecord, TapTester
from backend.ndt import contact_time as measured_contact_time
from sim.ndt import (
    NdtSimError,
    SimTapTester,
    TapperParams,
    contact_stiffness,
    contact_time,
    synthesize_taps,
)
from sim.structure import GFRP, DefectKind, LocalStructure

FS = 500e3


def _structure(rows: list[tuple[float, float, int, float, float]]) -> LocalStructure:
    a = np.array(rows, dtype=float)
    return LocalStructure(GFRP, a[:, 0], a[:, 1], a[:, 2].astype(np.int8), a[:, 3], a[:, 4])


NOMINAL = (0.015, np.nan, 0, 0.0, 0.04)  # 15 mm GFRP skin on 40 mm foam, between stiffeners
CASES = _structure(
    [
        NOMINAL,
        (0.015, np.nan, 0, 1.0, 0.0),  # over a stiffener
        (0.010, np.nan, 0, 0.0, 0.04),  # thinner skin
        (0.015, 0.005, int(DefectKind.back_drilled), 0.0, 0.04),
        (0.015, 0.002, int(DefectKind.back_drilled), 0.0, 0.04),
        (0.015, 0.004, int(DefectKind.delamination), 0.0, 0.04),
    ]
)


def test_nominal_hull_half_period_is_0_14_ms() -> None:
    tau = contact_time(contact_stiffness(CASES, TapperParams()), TapperParams().mass_kg)
    assert tau[0] == pytest.approx(0.14e-3, rel=0.05)


def test_thinner_or_defective_is_softer_and_slower() -> None:
    tau = contact_time(contact_stiffness(CASES, TapperParams()), TapperParams().mass_kg)
    stiff, nominal, thin, d5, d2, delam = tau[1], tau[0], tau[2], tau[3], tau[4], tau[5]
    assert stiff < nominal < thin < d5 < d2
    assert delam > 1.3 * nominal


def test_force_history_is_the_eq_6_1_half_sine() -> None:
    p = dataclasses.replace(TapperParams(), stiffness_jitter=0.0)
    sig = synthesize_taps(
        CASES, params=p, sample_rate_hz=FS, duration_s=3e-3, rng=np.random.default_rng(3)
    )
    want = np.pi * np.sqrt(p.mass_kg / contact_stiffness(CASES, p))
    np.testing.assert_allclose(sig.contact_time_s, want, rtol=1e-12)
    tau = measured_contact_time(sig.force_n, sample_rate_hz=FS)
    assert np.max(np.abs(tau / want - 1.0)) < 0.02
    # Peak force from the impulse 2·m·v of an elastic rebound: F0 = π·m·v/τ, within
    # the speed jitter (5 %) and the force noise.
    f0 = sig.force_n.max(axis=1)
    np.testing.assert_allclose(f0, np.pi * p.mass_kg * p.impact_speed_m_s / want, rtol=0.2)
    after = sig.t_s > 1.05 * want.max()
    assert np.std(sig.force_n[:, after]) < 2 * p.force_noise_rms


def test_jittered_taps_match_eq_6_1_on_average() -> None:
    structure = _structure([NOMINAL] * 64)
    p = TapperParams()
    sig = synthesize_taps(
        structure, params=p, sample_rate_hz=FS, duration_s=2e-3, rng=np.random.default_rng(4)
    )
    tau = measured_contact_time(sig.force_n, sample_rate_hz=FS)
    model = np.pi * np.sqrt(p.mass_kg / contact_stiffness(structure, p))
    assert np.median(tau) == pytest.approx(model[0], rel=0.02)
    assert 0.13e-3 < np.median(tau) < 0.15e-3
    assert np.std(tau) / np.median(tau) < 0.03


def test_sound_is_louder_over_compliant_regions() -> None:
    p = dataclasses.replace(TapperParams(), sound_noise_rms=0.0)
    sig = synthesize_taps(
        CASES, params=p, sample_rate_hz=FS, duration_s=4e-3, rng=np.random.default_rng(5)
    )
    energy = np.sum(sig.sound**2, axis=1)
    assert energy[1] < energy[0] < energy[4]


def test_sim_tap_tester_implements_the_protocol() -> None:
    pose = np.eye(4)
    pose[:3, 3] = [0.2, 0.1, 0.0]
    seen: list[np.ndarray] = []

    def query(points: np.ndarray) -> LocalStructure:
        seen.append(points)
        return _structure([NOMINAL] * points.shape[0])

    tapper = SimTapTester(lambda: pose, query, rng=np.random.default_rng(0))
    assert isinstance(tapper, TapTester)
    rec = tapper.tap()
    assert isinstance(rec, TapRecord)
    assert rec.force_n.shape == rec.sound.shape == rec.t_s.shape
    np.testing.assert_array_equal(rec.T_base_tcp, pose)
    # Footprint (7 points within 5 mm) and the semi-local rings (2 × 8 points).
    assert seen[0].shape == (7, 3) and seen[1].shape == (16, 3)
    assert np.max(np.linalg.norm(seen[0] - pose[:3, 3], axis=1)) == pytest.approx(0.005)
    assert np.max(np.linalg.norm(seen[1] - pose[:3, 3], axis=1)) == pytest.approx(0.04)


def test_record_shorter_than_contact_is_rejected() -> None:
    with pytest.raises(NdtSimError, match="shorter than the longest contact") as err:
        synthesize_taps(
            CASES,
            params=TapperParams(),
            sample_rate_hz=FS,
            duration_s=1e-4,
            rng=np.random.default_rng(0),
        )
    assert err.value.field == "duration_s"
