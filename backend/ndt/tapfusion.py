"""Tap-test force/sound fusion (SPEC §5.11, thesis ch. 6, Eqs. 6.1–6.9).

Per tap, with force f(t) and sound s(t) over a window [0, T) from first contact (T =
half or full contact period) and their DFTs F(f_i), s(f_i):

* contact time τ from the force pulse (Eq. 6.1 is its model, τ = π√(m/k));
* full sound energy E = Σ_t |s(t)|² (Eq. 6.2);
* frequency kernel H_ij = s(f_i)·conj(F(f_j)) / ‖F‖² (Eq. 6.4), ‖F‖² = Σ_j |F(f_j)|²,
  split into its diagonal H∥ and off-diagonal H⊥;
* matrix-trace energy E_ε = Σ_i |H∥_ii F(f_i)|² (Eq. 6.8), a structure/thickness map;
* modal-conversion metric q = ‖H⊥‖²_F / ‖H‖²_F (Eq. 6.9), a defect map.

Because H is the outer product s·F^H/‖F‖², the norms have closed forms used here:
‖H‖²_F = ‖s‖²/‖F‖², ‖H∥‖²_F = Σ_i |s_i|²|F_i|²/‖F‖⁴, so
q = 1 − Σ_i |s_i|²|F_i|² / (‖s‖²·‖F‖²) and E_ε = Σ_i |s_i|²|F_i|⁴/‖F‖⁴.
:func:`frequency_kernel` builds the explicit matrix for checking and display.
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from .errors import NdtError


class TapMetrics(NamedTuple):
    """Per-tap fusion values, each (N,).

    Attributes:
        contact_time_s: Contact time τ [s] measured on the force pulse.
        energy: Full sound energy E over the window [Pa²·samples].
        trace_energy: Matrix-trace energy E_ε [Pa²·samples].
        q: Modal-conversion metric in [0, 1]; NaN for a silent window (0/0).
    """

    contact_time_s: NDArray[np.float64]
    energy: NDArray[np.float64]
    trace_energy: NDArray[np.float64]
    q: NDArray[np.float64]


def _as_2d(x: ArrayLike, name: str) -> NDArray[np.float64]:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 1:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] < 4:
        raise NdtError(f"{name} must have shape (N, S) with S >= 4, got {np.shape(x)}", field=name)
    return a


def contact_time(
    force_n: ArrayLike, *, sample_rate_hz: float, threshold: float = 0.05
) -> NDArray[np.float64]:
    """Contact time τ of each force pulse, from its impulse and energy.

    For the half-sine of Eq. 6.1, I = ∫F dt = 2F0τ/π and W = ∫F² dt = F0²τ/2, so
    τ = π²·I²/(8·W) whatever the peak. The integrals run over the samples above
    ``threshold``·peak around the peak, widened by 3 samples each side; this uses every
    sample of the pulse and is far less noise-sensitive than threshold crossings.

    Args:
        force_n: (N, S) force histories [N], sample 0 at first contact.
        sample_rate_hz: Sampling rate [Hz].
        threshold: Fraction of the peak force in (0, 1) that delimits the pulse.

    Returns:
        (N,) contact times [s]; NaN where the pulse touches the end of the record.
    """
    if not 0.0 < threshold < 1.0:
        raise NdtError(f"threshold must be in (0, 1), got {threshold}", field="threshold")
    if sample_rate_hz <= 0.0:
        raise NdtError(f"sample_rate_hz must be > 0, got {sample_rate_hz}", field="sample_rate_hz")
    f = _as_2d(force_n, "force_n")
    n, s = f.shape
    rows = np.arange(n)
    peak_idx = np.argmax(f, axis=1)
    level = threshold * f[rows, peak_idx]
    above = f >= level[:, None]
    run_id = np.cumsum(~above, axis=1)
    run = above & (run_id == run_id[rows, peak_idx][:, None])
    i0 = np.argmax(run, axis=1) - 3
    i1 = s - 1 - np.argmax(run[:, ::-1], axis=1) + 3
    ok = i1 < s
    idx = np.arange(s)[None, :]
    pulse = (idx >= i0[:, None]) & (idx <= i1[:, None])
    dt = 1.0 / sample_rate_hz
    impulse = np.sum(np.where(pulse, f, 0.0), axis=1) * dt
    work = np.sum(np.where(pulse, f * f, 0.0), axis=1) * dt
    with np.errstate(divide="ignore", invalid="ignore"):
        tau = np.pi**2 * impulse**2 / (8.0 * work)
    return np.where(ok & (work > 0.0), tau, np.nan)


def window_length_s(contact_time_s: ArrayLike, which: Literal["half", "full"] = "half") -> float:
    """Analysis window from the observed contact period: the median τ, doubled for "full".

    The thesis takes one window for the whole map (T = 0.14 ms observed half-period,
    t/T = 1 for the full sinusoidal period), so maps stay comparable between taps.
    """
    tau = np.asarray(contact_time_s, dtype=np.float64)
    tau = tau[np.isfinite(tau)]
    if tau.size == 0:
        raise NdtError("no finite contact time to set the window from", field="contact_time_s")
    if which not in ("half", "full"):
        raise NdtError(f"which must be 'half' or 'full', got {which!r}", field="which")
    return float(np.median(tau) * (1.0 if which == "half" else 2.0))


def tap_spectra(
    force_n: ArrayLike, sound: ArrayLike, *, sample_rate_hz: float, window_s: float
) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
    """DFTs of force and sound over the window [0, window_s) from first contact.

    Returns:
        F: (N, K) force spectrum; s: (N, K) sound spectrum (K = n_window//2 + 1).
    """
    f = _as_2d(force_n, "force_n")
    snd = _as_2d(sound, "sound")
    if f.shape != snd.shape:
        raise NdtError(f"force {f.shape} and sound {snd.shape} differ in shape", field="sound")
    n_w = round(window_s * sample_rate_hz)
    if not 4 <= n_w <= f.shape[1]:
        raise NdtError(
            f"window of {n_w} samples must be within [4, {f.shape[1]}]", field="window_s"
        )
    return np.fft.rfft(f[:, :n_w], axis=-1), np.fft.rfft(snd[:, :n_w], axis=-1)


def frequency_kernel(
    sound_spectrum: ArrayLike, force_spectrum: ArrayLike
) -> NDArray[np.complex128]:
    """Eq. 6.4: H_ij = s(f_i)·conj(F(f_j)) / ‖F‖² of one tap.

    Args:
        sound_spectrum: (K,) sound DFT.
        force_spectrum: (K,) force DFT.

    Returns:
        (K, K) complex kernel.
    """
    s = np.asarray(sound_spectrum, dtype=np.complex128).reshape(-1)
    f = np.asarray(force_spectrum, dtype=np.complex128).reshape(-1)
    return np.asarray(np.outer(s, np.conj(f)) / np.sum(np.abs(f) ** 2), dtype=np.complex128)


def kernel_split(H: ArrayLike, force_spectrum: ArrayLike) -> tuple[float, float]:
    """(E_ε, q) of one explicit kernel: Eqs. 6.8 and 6.9 by their definitions."""
    h = np.asarray(H, dtype=np.complex128)
    f = np.asarray(force_spectrum, dtype=np.complex128).reshape(-1)
    h_par = np.diag(np.diag(h))
    h_perp = h - h_par
    e_eps = float(np.sum(np.abs(h_par @ f) ** 2))
    q = float(np.linalg.norm(h_perp) ** 2 / np.linalg.norm(h) ** 2)
    return e_eps, q


def tap_metrics(
    force_n: ArrayLike, sound: ArrayLike, *, sample_rate_hz: float, window_s: float
) -> TapMetrics:
    """τ, E, E_ε and q of each tap over one window (closed forms, module docstring).

    Args:
        force_n: (N, S) force histories [N] from first contact.
        sound: (N, S) microphone histories [Pa].
        sample_rate_hz: Sampling rate [Hz].
        window_s: Analysis window from first contact [s] (see :func:`window_length_s`).

    Returns:
        :class:`TapMetrics`.
    """
    f = _as_2d(force_n, "force_n")
    snd = _as_2d(sound, "sound")
    F, S = tap_spectra(f, snd, sample_rate_hz=sample_rate_hz, window_s=window_s)
    n_w = round(window_s * sample_rate_hz)
    energy = np.sum(snd[:, :n_w] ** 2, axis=1)
    pf = np.abs(F) ** 2
    ps = np.abs(S) ** 2
    nf = pf.sum(axis=1)
    ns = ps.sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        q = 1.0 - np.sum(ps * pf, axis=1) / (ns * nf)
        trace = np.sum(ps * pf**2, axis=1) / nf**2
    # Parseval: Σ_i over the one-sided spectrum weighs bins unlike the time sum, which
    # is why E stays a time-domain sum (Eq. 6.2) and E_ε a spectral one (Eq. 6.8).
    return TapMetrics(
        contact_time_s=contact_time(f, sample_rate_hz=sample_rate_hz),
        energy=energy,
        trace_energy=trace,
        q=q,
    )


def smooth_map(
    image: ArrayLike, *, cell_m: float, window_m: float = 0.05, log: bool = True
) -> NDArray[np.float64]:
    """NaN-aware box smoothing of a map (the thesis' 50 × 50 mm rolling average).

    Args:
        image: (H, W) map, NaN where not measured (e.g. ``cscan_grid(...).image``).
        cell_m: Cell edge of the map [m].
        window_m: Edge of the square averaging window [m].
        log: Average log10 of the values (maps are shown on a log scale); values ≤ 0
            count as missing.

    Returns:
        (H, W) smoothed map (log10 units when ``log``), NaN where the window saw nothing.
    """
    img = np.asarray(image, dtype=np.float64)
    if img.ndim != 2:
        raise NdtError(f"image must be 2D, got shape {img.shape}", field="image")
    if not cell_m > 0.0 or not window_m > 0.0:
        raise NdtError("cell_m and window_m must be > 0", field="window_m")
    if log:
        with np.errstate(divide="ignore", invalid="ignore"):
            img = np.where(img > 0.0, np.log10(img), np.nan)
    size = max(1, round(window_m / cell_m))
    valid = np.isfinite(img)
    total = ndimage.uniform_filter(np.where(valid, img, 0.0), size=size, mode="constant")
    count = ndimage.uniform_filter(valid.astype(np.float64), size=size, mode="constant")
    with np.errstate(divide="ignore", invalid="ignore"):
        out = total / count
    return np.where(count > 1e-9, out, np.nan)
