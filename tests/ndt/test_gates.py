"""Gates on analytic pulses: envelope, sub-sample peaks, interface-triggered gates."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from backend.ndt import NdtError, depth_from_tof, envelope, front_wall, gate, probe_offset_m

FS = 100e6
SIGMA = 0.125e-6


def _burst(t0: float, amp: float, f: float = 5e6, n: int = 3000) -> np.ndarray:
    t = np.arange(n) / FS
    return amp * np.exp(-((t - t0) ** 2) / (2 * SIGMA**2)) * np.cos(2 * np.pi * f * (t - t0) + 0.4)


def test_envelope_of_a_gaussian_burst_is_its_gaussian() -> None:
    x = _burst(10e-6, 0.8)
    t = np.arange(x.size) / FS
    want = 0.8 * np.exp(-((t - 10e-6) ** 2) / (2 * SIGMA**2))
    assert np.max(np.abs(envelope(x)[0] - want)) < 2e-3


@settings(max_examples=30, deadline=None)
@given(t0=st.floats(5e-6, 20e-6), amp=st.floats(0.01, 1.0))
def test_peak_time_is_sub_sample(t0: float, amp: float) -> None:
    res = gate(_burst(t0, amp)[None], 1e-6, 29e-6, sample_rate_hz=FS)
    # 10 ns sampling; parabolic interpolation on the envelope is good to < 1 ns.
    assert abs(res.time_of_flight_s[0] - t0) < 1e-9
    assert res.amplitude[0] == pytest.approx(amp, rel=5e-3)


def test_interface_triggered_first_echo_follows_the_front_wall() -> None:
    t_fw = np.array([12e-6, 13.3e-6, 14.1e-6])
    dt = np.array([1.2e-6, 3.0e-6, 4.7e-6])
    scans = np.stack(
        [
            _burst(a, 0.5) + _burst(a + b, 0.05) + _burst(a + b + 1.5e-6, 0.2)
            for a, b in zip(t_fw, dt, strict=True)
        ]
    )
    fw = front_wall(scans, sample_rate_hz=FS, search_end_s=20e-6)
    np.testing.assert_allclose(fw.time_of_flight_s, t_fw, atol=1e-9)
    first = gate(
        scans,
        0.6e-6,
        8e-6,
        sample_rate_hz=FS,
        trigger_s=fw.time_of_flight_s,
        mode="first",
        threshold=0.02,
    )
    np.testing.assert_allclose(first.time_of_flight_s, dt, atol=1e-9)
    np.testing.assert_allclose(first.amplitude, 0.05, rtol=0.02)
    peak = gate(scans, 0.6e-6, 8e-6, sample_rate_hz=FS, trigger_s=fw.time_of_flight_s)
    np.testing.assert_allclose(peak.time_of_flight_s, dt + 1.5e-6, atol=1e-9)


def test_no_echo_above_threshold_gives_nan_time_but_an_amplitude() -> None:
    scans = _burst(10e-6, 0.01)[None]
    res = gate(scans, 5e-6, 15e-6, sample_rate_hz=FS, mode="first", threshold=0.5)
    assert np.isnan(res.time_of_flight_s[0])
    assert res.amplitude[0] == pytest.approx(0.01, rel=0.02)
    nan_trig = gate(scans, 0, 1e-6, sample_rate_hz=FS, trigger_s=[np.nan])
    assert np.isnan(nan_trig.time_of_flight_s[0]) and np.isnan(nan_trig.amplitude[0])


def test_depth_and_offset_formulas() -> None:
    assert depth_from_tof(np.array([2 * 0.007 / 2950]), velocity_m_s=2950)[0] == pytest.approx(
        0.007
    )
    off = probe_offset_m(
        np.array([2 * 0.0105 / 1480]), couplant_velocity_m_s=1480, delay_path_m=0.01
    )
    assert off[0] == pytest.approx(0.0005)


def test_bad_gates_are_rejected_with_the_field() -> None:
    scans = np.zeros((2, 100))
    with pytest.raises(NdtError, match="must be > start_s") as err:
        gate(scans, 2e-6, 1e-6, sample_rate_hz=FS)
    assert err.value.field == "end_s"
    with pytest.raises(NdtError, match="needs a threshold"):
        gate(scans, 0, 1e-6, sample_rate_hz=FS, mode="first")
    with pytest.raises(NdtError, match="trigger_s has 1 values for 2"):
        gate(scans, 0, 1e-6, sample_rate_hz=FS, trigger_s=[0.0])
    with pytest.raises(NdtError, match=r"shape \(N, S\)"):
        gate(np.zeros((2, 2, 2)), 0, 1e-6, sample_rate_hz=FS)
