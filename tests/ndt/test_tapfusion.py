"""Tap-test fusion: Eqs. 6.2–6.9 by definition, and defect maps of a simulated hull panel."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy import ndimage

from backend.ndt import (
    NdtError,
    TapMetrics,
    contact_time,
    cscan_grid,
    frequency_kernel,
    kernel_split,
    smooth_map,
    tap_metrics,
    tap_spectra,
    window_length_s,
)
from sim.ndt import SimTapTester
from tests.ndt.structures import HullPanel

FS = 500e3

signals = arrays(np.float64, (2, 64), elements=st.floats(-10, 10, allow_nan=False))


@settings(max_examples=40, deadline=None)
@given(force=signals, sound=signals)
def test_closed_forms_equal_the_explicit_kernel(force: np.ndarray, sound: np.ndarray) -> None:
    force = force + 20.0  # a force pulse is one-signed; keeps ‖F‖ away from 0
    assume(np.all(np.sum(sound[:, :40] ** 2, axis=1) > 1e-6))  # q is 0/0 in silence
    window = 40 / FS
    m = tap_metrics(force, sound, sample_rate_hz=FS, window_s=window)
    F, S = tap_spectra(force, sound, sample_rate_hz=FS, window_s=window)
    for i in range(2):
        H = frequency_kernel(S[i], F[i])
        e_eps, q = kernel_split(H, F[i])
        assert m.q[i] == pytest.approx(q, rel=1e-9, abs=1e-12)
        assert m.trace_energy[i] == pytest.approx(e_eps, rel=1e-9, abs=1e-9)
        assert 0.0 <= m.q[i] <= 1.0
        assert m.energy[i] == pytest.approx(np.sum(sound[i, :40] ** 2))


def test_sound_proportional_to_force_in_one_bin_has_no_modal_conversion() -> None:
    t = np.arange(64) / FS
    f = 1.0 + np.cos(2 * np.pi * 4 * FS / 64 * t)
    H = frequency_kernel(np.fft.rfft(3.0 * f), np.fft.rfft(f))
    # s = 3F: H has rank one; with F in two bins, q = 1 − Σ|F|⁴/(Σ|F|²)² exactly.
    pf = np.abs(np.fft.rfft(f)) ** 2
    assert kernel_split(H, np.fft.rfft(f))[1] == pytest.approx(1 - np.sum(pf**2) / np.sum(pf) ** 2)


@pytest.mark.parametrize("tau", [0.07e-3, 0.14e-3, 0.9e-3])
def test_contact_time_of_a_noisy_half_sine(tau: float) -> None:
    rng = np.random.default_rng(0)
    t = np.arange(1000) / FS
    f = np.where(t <= tau, 300.0 * np.sin(np.pi * t / tau), 0.0) + rng.normal(0, 0.5, (20, t.size))
    assert np.max(np.abs(contact_time(f, sample_rate_hz=FS) / tau - 1)) < 0.01


def test_window_and_smoothing() -> None:
    assert window_length_s([1e-4, 1.4e-4, 5e-4], "full") == pytest.approx(2.8e-4)
    img = np.full((6, 6), np.nan)
    img[2:4, 2:4] = 100.0
    img[0, 0] = 1.0
    sm = smooth_map(img, cell_m=0.01, window_m=0.03)
    assert sm[2, 2] == pytest.approx(2.0)  # log10, NaNs ignored
    assert np.isnan(sm[5, 5]) and sm[0, 0] == pytest.approx(0.0)
    with pytest.raises(NdtError, match="which must be 'half' or 'full'"):
        window_length_s([1e-4], "long")  # type: ignore[arg-type]


CELL = 0.0125  # 50 mm smoothing = 4 cells


@cache
def _panel_scan() -> tuple[HullPanel, np.ndarray, TapMetrics, TapMetrics]:
    panel = HullPanel()
    xs = np.arange(CELL / 2, 0.6, CELL)
    ys = np.arange(CELL / 2, 0.4, CELL)
    X, Y = np.meshgrid(xs, ys)
    xy = np.stack([X.ravel(), Y.ravel()], axis=1)
    T = np.tile(np.eye(4), (xy.shape[0], 1, 1))
    T[:, :2, 3] = xy
    tapper = SimTapTester(
        lambda: np.eye(4), lambda p: panel.structure_at(p[:, :2]), rng=np.random.default_rng(11)
    )
    sig = tapper.tap_at(T)
    tau = contact_time(sig.force_n, sample_rate_hz=FS)
    half = tap_metrics(
        sig.force_n, sig.sound, sample_rate_hz=FS, window_s=window_length_s(tau, "half")
    )
    full = tap_metrics(
        sig.force_n, sig.sound, sample_rate_hz=FS, window_s=window_length_s(tau, "full")
    )
    return panel, xy, half, full


def _maps(values: np.ndarray) -> np.ndarray:
    _, xy, _, _ = _panel_scan()
    return smooth_map(cscan_grid(xy, values, CELL, origin_m=[0, 0]).image, cell_m=CELL)


def _masks() -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    panel, xy, _, _ = _panel_scan()

    def grid(v: np.ndarray) -> np.ndarray:
        return cscan_grid(xy, v, CELL, origin_m=[0, 0]).image > 0.5

    defects = [grid(d.contains(xy).astype(float)) for d in panel.defects]
    near = ndimage.binary_dilation(np.any(defects, axis=0), iterations=2)  # 25 mm
    bays = grid((panel.structure_at(xy).stiffener == 0).astype(float))
    return defects, near, bays


def _top(img: np.ndarray, fraction: float = 0.1) -> np.ndarray:
    return np.asarray(img >= np.nanquantile(img, 1 - fraction))


def test_half_period_tap_metrics_on_the_hull_panel() -> None:
    _, _, half, _ = _panel_scan()
    nominal = np.median(half.contact_time_s)
    assert 0.13e-3 < nominal < 0.15e-3  # the thesis' observed half-period

    defects, near, bays = _masks()
    q_top = _top(_maps(half.q))
    for d in defects:
        assert np.mean(q_top[d]) >= 0.5  # each defect is (mostly) a top region of q
    q_precision = np.mean(near[q_top])
    assert q_precision >= 0.8

    e_top = _top(_maps(half.energy))
    e_precision = np.mean(near[e_top])
    assert e_precision < q_precision - 0.2
    false_e = e_top & ~near
    # E alone: its false positives lie between the stiffeners.
    assert np.mean(bays[false_e]) > 0.9
