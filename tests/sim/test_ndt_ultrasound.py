"""Synthetic A-scans against ground truth: a 7 mm CFRP line with two delaminations."""

from __future__ import annotations

import numpy as np
import pytest

from backend.ndt import front_wall, gate, probe_offset_m
from sim.ndt import NdtSimError, synthesize_ascans
from sim.ndt.ultrasound import WATER_WEDGE
from sim.structure import CFRP, DefectKind, LocalStructure
from tests.ndt.structures import RectDefect, first_echo_depth, flat_cfrp, line_scans

FS = 100e6
DELAY = 0.010
DEFECTS = [
    RectDefect(0.020, 0.035, -1.0, 1.0, 0.0020, DefectKind.delamination),
    RectDefect(0.055, 0.070, -1.0, 1.0, 0.0045, DefectKind.delamination),
]


def _line(
    frequency_hz: float, seed: int = 0
) -> tuple[np.ndarray, LocalStructure, np.ndarray, np.ndarray]:
    x = np.arange(0.0, 0.09, 0.001)
    xy = np.stack([x, np.zeros_like(x)], axis=1)
    structure = flat_cfrp(xy, DEFECTS)
    film, scans = line_scans(structure, DELAY, frequency_hz, np.random.default_rng(seed))
    return x, structure, film, scans


@pytest.mark.parametrize("frequency_hz", [5e6, 10e6])
def test_gates_find_back_wall_and_defects(frequency_hz: float) -> None:
    _x, structure, film, scans = _line(frequency_hz)
    fw, depth = first_echo_depth(scans, CFRP.velocity_m_s)
    # Front-wall probe offset: the couplant film within noise (a few µm).
    offset = probe_offset_m(fw.time_of_flight_s, delay_path_m=DELAY)
    assert np.max(np.abs(offset - film)) < 5e-6
    defect = structure.defect_kind != 0
    assert np.all(np.isfinite(depth))
    assert np.max(np.abs(depth[~defect] - 0.007)) < 0.1e-3
    truth = structure.defect_depth_m[defect]
    assert np.max(np.abs(depth[defect] - truth)) < 0.15e-3
    assert set(np.round(truth * 1e4).astype(int)) == {20, 45}

    back = gate(scans, 4.2e-6, 5.3e-6, sample_rate_hz=FS, trigger_s=fw.time_of_flight_s)
    assert np.max(back.amplitude[defect]) < 0.4 * np.min(back.amplitude[~defect])


def test_attenuation_weakens_the_higher_frequency_back_wall() -> None:
    amps = {}
    for f in (5e6, 10e6):
        _, structure, _, scans = _line(f)
        fw = front_wall(scans, sample_rate_hz=FS, search_end_s=20e-6)
        bw = gate(scans, 4.2e-6, 5.3e-6, sample_rate_hz=FS, trigger_s=fw.time_of_flight_s)
        amps[f] = float(np.median(bw.amplitude[structure.defect_kind == 0]))
    # 400 dB/(m·MHz) over 14 mm: −28 dB at 5 MHz, −56 dB at 10 MHz before the Gaussian
    # spectrum shifts down; the ratio must show most of that difference.
    ratio_db = 20 * np.log10(amps[5e6] / amps[10e6])
    assert 15.0 < ratio_db < 30.0


def test_front_wall_amplitude_and_reverberation_times() -> None:
    structure = flat_cfrp(np.zeros((1, 2)), [])
    scans = synthesize_ascans(
        structure,
        np.array([DELAY]),
        frequency_hz=5e6,
        sample_rate_hz=FS,
        duration_s=40e-6,
        rng=np.random.default_rng(1),
        noise_rms=0.0,
    )
    z_w = WATER_WEDGE.density_kg_m3 * WATER_WEDGE.velocity_m_s
    z_m = CFRP.density_kg_m3 * CFRP.velocity_m_s
    r12 = (z_m - z_w) / (z_m + z_w)
    fw = front_wall(scans, sample_rate_hz=FS, search_end_s=20e-6)
    t_fw = 2 * DELAY / WATER_WEDGE.velocity_m_s
    assert fw.time_of_flight_s[0] == pytest.approx(t_fw, abs=1e-9)
    assert fw.amplitude[0] == pytest.approx(r12, rel=0.01)
    reverb = gate(scans, 1.9 * t_fw, 2.1 * t_fw, sample_rate_hz=FS)
    assert reverb.time_of_flight_s[0] == pytest.approx(2 * t_fw, abs=2e-9)
    assert reverb.amplitude[0] == pytest.approx(
        r12**2 * WATER_WEDGE.transducer_reflection, rel=0.02
    )


def test_back_drilled_hole_leaves_no_back_wall() -> None:
    xy = np.array([[0.0, 0.0], [1.0, 0.0]])
    structure = flat_cfrp(xy, [RectDefect(-0.5, 0.5, -1, 1, 0.003, DefectKind.back_drilled)])
    scans = synthesize_ascans(
        structure,
        np.full(2, DELAY),
        frequency_hz=5e6,
        sample_rate_hz=FS,
        duration_s=30e-6,
        rng=np.random.default_rng(2),
        reverberations=0,
    )
    fw = front_wall(scans, sample_rate_hz=FS, search_end_s=20e-6)
    bw = gate(scans, 4.4e-6, 5.1e-6, sample_rate_hz=FS, trigger_s=fw.time_of_flight_s)
    assert bw.amplitude[0] < 1e-3 < bw.amplitude[1]


def test_beam_weights_average_rays() -> None:
    xy = np.array([[0.0, 0.0], [1.0, 0.0]])
    structure = flat_cfrp(xy, [RectDefect(-0.5, 0.5, -1, 1, 0.003, DefectKind.delamination)])

    def synth(weights: np.ndarray | None) -> np.ndarray:
        return synthesize_ascans(
            structure,
            np.full(2, DELAY),
            frequency_hz=5e6,
            sample_rate_hz=FS,
            duration_s=30e-6,
            noise_rms=0.0,
            rng=np.random.default_rng(0),
            beam_weights=weights,
        )

    single = synth(None)
    mixed = synth(np.array([0.25, 0.75]))
    np.testing.assert_allclose(mixed[0], 0.25 * single[0] + 0.75 * single[1], atol=1e-12)


def test_bad_inputs_name_the_field() -> None:
    structure = flat_cfrp(np.zeros((3, 2)), [])
    rng = np.random.default_rng(0)
    with pytest.raises(NdtSimError, match="couplant_offset_m has 2 values") as err:
        synthesize_ascans(
            structure, np.zeros(2), frequency_hz=5e6, sample_rate_hz=FS, duration_s=1e-5, rng=rng
        )
    assert err.value.field == "couplant_offset_m"
    with pytest.raises(NdtSimError, match="below twice the band edge"):
        synthesize_ascans(
            structure, np.zeros(3), frequency_hz=10e6, sample_rate_hz=20e6, duration_s=1e-5, rng=rng
        )


def test_echo_spectra_equal_the_direct_sum_of_exponentials() -> None:
    """The blocked factorisation is the plain Σ a·exp(-z·f), to rounding, for any block."""
    from sim.ndt.ultrasound import echo_spectra

    rng = np.random.default_rng(3)
    S, T, n, f0, df = 7, 23, 301, 1.3e6, 24_414.0625
    # Attenuation·path up to ~2e-7 s (a strong decay) and delays up to 40 µs.
    z = rng.uniform(0, 2e-7, (S, T)) + 2j * np.pi * rng.uniform(0, 40e-6, (S, T))
    a = rng.normal(size=(S, T))
    f = f0 + df * np.arange(n)
    direct = (a[..., None] * np.exp(-z[..., None] * f)).sum(axis=1)
    for block in (1, 5, 24, 400):
        got = echo_spectra(z, a, f0, df, n, block=block)
        assert got.shape == (S, n)
        assert np.abs(got - direct).max() < 1e-12 * np.abs(a).sum(axis=1).max()
