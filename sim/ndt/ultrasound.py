"""Synthetic pulse-echo A-scans of a conformable-wedge (CW) contact probe.

The model is a sum of echoes of one Gaussian-modulated tone burst, built in the
frequency domain so each echo gets its own attenuation ``exp(-α(f)·L)`` and delay:

* main bang (the transducer ringing at firing), at ``t = 4σ_t``;
* front wall at ``t_fw = 2·o/c_w`` (``o`` the water-equivalent path from the
  transducer face to the part surface through the wedge and couplant), amplitude
  ``R12 = (Z_m − Z_w)/(Z_m + Z_w)``, plus wedge reverberations at ``k·t_fw`` with
  amplitude ``R12^k·R_tr^(k−1)``;
* a reflector at depth ``z`` (defect or back wall) at ``t_fw + 2z/c_m``, amplitude
  ``T12·T21·R``, and its material multiples ``k`` at ``t_fw + 2kz/c_m`` with
  amplitude ``T12·T21·R^k·R21^(k−1)``; attenuation over the path ``L = 2kz``;
* under a defect with reflection ``R_d`` the back wall is shadowed by ``(1 − R_d²)``
  (two passes through the defect interface); a back-drilled hole leaves no back wall;
* white electronic noise of standard deviation ``noise_rms``.

Attenuation is linear in frequency, ``α(f) = a·f/(8.686·10⁶)`` [Np/m] with ``a`` the
material's dB/(m·MHz); it lowers the echo's centre frequency but not its envelope time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from threadpoolctl import threadpool_limits

from sim.structure import DefectKind, LocalStructure

from .errors import NdtSimError

_DB_PER_NEPER = 20.0 / np.log(10.0)

# Pressure reflection coefficients seen from inside the laminate. A delamination
# or disbond is an air gap with some residual contact, a back-drilled hole is air.
DEFECT_REFLECTION: dict[int, float] = {
    int(DefectKind.none): 0.0,
    int(DefectKind.delamination): -0.9,
    int(DefectKind.disbond): -0.95,
    int(DefectKind.back_drilled): -1.0,
}


@dataclass(frozen=True)
class Couplant:
    """The water-matched wedge + gel couplant path of the CW probe.

    Attributes:
        velocity_m_s: Sound velocity [m/s].
        density_kg_m3: Density [kg/m³].
        transducer_reflection: Pressure reflection at the transducer face for waves
            returning through the wedge (drives the wedge reverberations).
    """

    velocity_m_s: float = 1480.0
    density_kg_m3: float = 1000.0
    transducer_reflection: float = 0.5


WATER_WEDGE = Couplant()

FOAM_IMPEDANCE_RAYL = 0.1e6
STIFFENER_IMPEDANCE_FRACTION = 0.9


@dataclass(frozen=True)
class _Echoes:
    """Echo list: each field (E, M) for E echoes of M rays."""

    delay_s: NDArray[np.float64]
    amplitude: NDArray[np.float64]
    path_m: NDArray[np.float64]


def pulse_sigma_s(frequency_hz: float, bandwidth: float) -> float:
    """Time standard deviation [s] of the Gaussian envelope for a −6 dB fractional bandwidth."""
    sigma_f = bandwidth * frequency_hz / (2.0 * np.sqrt(2.0 * np.log(2.0)))
    return float(1.0 / (2.0 * np.pi * sigma_f))


def _echo_list(
    structure: LocalStructure,
    offset_m: NDArray[np.float64],
    couplant: Couplant,
    reverberations: int,
    main_bang_s: float,
    main_bang_amplitude: float,
) -> _Echoes:
    mat = structure.material
    c_m = mat.velocity_m_s
    z_w = couplant.density_kg_m3 * couplant.velocity_m_s
    z_m = mat.density_kg_m3 * c_m
    r12 = (z_m - z_w) / (z_m + z_w)
    r21 = -r12
    t12_t21 = 1.0 - r12**2
    m = offset_m.shape[0]
    t_fw = 2.0 * offset_m / couplant.velocity_m_s
    zeros = np.zeros(m)

    delays = [np.full(m, main_bang_s)]
    amps = [np.full(m, main_bang_amplitude)]
    paths = [zeros]
    for k in range(1, reverberations + 2):
        delays.append(k * t_fw)
        amps.append(np.full(m, r12**k * couplant.transducer_reflection ** (k - 1)))
        paths.append(zeros)

    kind = structure.defect_kind.astype(np.int64)
    r_d = np.vectorize(lambda c: DEFECT_REFLECTION.get(int(c), 0.0), otypes=[float])(kind)
    has_defect = (kind != int(DefectKind.none)) & np.isfinite(structure.defect_depth_m)
    r_d = np.where(has_defect, r_d, 0.0)
    z_d = np.where(has_defect, np.nan_to_num(structure.defect_depth_m, nan=0.0), 0.0)

    s = np.clip(structure.stiffener, 0.0, 1.0)
    z_core = np.where(structure.core_thickness_m > 0.0, FOAM_IMPEDANCE_RAYL, 0.0)
    z_back = s * STIFFENER_IMPEDANCE_FRACTION * z_m + (1.0 - s) * z_core
    r_bw = (z_back - z_m) / (z_back + z_m)
    shadow = 1.0 - r_d**2
    thickness = structure.thickness_m

    # The reverberation count also bounds the material multiples: a few are enough
    # to show what a gate has to ignore.
    for k in range(1, reverberations + 2):
        gain_k = t12_t21 * r21 ** (k - 1)
        delays.append(t_fw + 2.0 * k * z_d / c_m)
        amps.append(np.where(has_defect, gain_k * r_d**k, 0.0))
        paths.append(2.0 * k * z_d)
        delays.append(t_fw + 2.0 * k * thickness / c_m)
        amps.append(gain_k * r_bw**k * shadow**k)
        paths.append(2.0 * k * thickness)
    return _Echoes(np.stack(delays), np.stack(amps), np.stack(paths))


def echo_spectra(
    z: NDArray[np.complex128],
    amplitude: NDArray[np.float64],
    f0: float,
    df: float,
    n: int,
    block: int = 24,
) -> NDArray[np.complex128]:
    """``S[s, j] = Σ_t a[s, t]·exp(-z[s, t]·(f0 + j·df))`` (S, n): T echo terms per A-scan.

    Over a uniform frequency grid each exponential factors into a block of ``block``
    exponentials and the powers of the block step,
    ``exp(-z·(f0 + (b·B + i)·df)) = exp(-z·b·B·df) · exp(-z·(f0 + i·df))``, so the sum over
    terms is one small matrix product per A-scan, ``(steps·a)ᵀ · base``: ``n/B + B``
    exponentials per term instead of ``n`` and no (terms × frequencies) array; each product
    is exact to rounding (no accumulated error).

    Args:
        z: Complex rates (S, T) [s] (attenuation·path + 2πi·delay).
        amplitude: Term amplitudes (S, T).
        f0: First frequency [Hz].
        df: Frequency step [Hz].
        n: Number of frequencies.
        block: Exponentials per block.
    """
    z = np.asarray(z, dtype=np.complex128)
    base = np.exp(-z[..., None] * (f0 + df * np.arange(block)))  # (S, T, B)
    steps = np.exp(-z[..., None] * ((block * df) * np.arange(-(-n // block))))  # (S, T, nb)
    steps *= np.asarray(amplitude, dtype=np.float64)[..., None]
    # S small products: BLAS threads only contend (on a busy 2-core machine a threaded
    # OpenBLAS took 1.4 s for what one thread does in 5 ms).
    with threadpool_limits(1, user_api="blas"):
        out = np.matmul(steps.transpose(0, 2, 1), base)  # (S, nb, B)
    sums: NDArray[np.complex128] = out.reshape(len(z), -1)[:, :n]
    return sums


def synthesize_ascans(
    structure: LocalStructure,
    couplant_offset_m: NDArray[np.float64],
    *,
    frequency_hz: float,
    sample_rate_hz: float,
    duration_s: float,
    rng: np.random.Generator,
    bandwidth: float = 0.6,
    couplant: Couplant = WATER_WEDGE,
    noise_rms: float = 1e-4,
    reverberations: int = 2,
    main_bang_amplitude: float = 1.0,
    beam_weights: NDArray[np.float64] | None = None,
    chunk: int = 256,
) -> NDArray[np.float64]:
    """Synthesise pulse-echo A-scans of N probe positions.

    Args:
        structure: What lies under each ray; M = N rays, or N·K with ``beam_weights``.
        couplant_offset_m: Water-equivalent path (M,) from the transducer face to the
            part surface along the beam (wedge delay line + couplant film) [m].
        frequency_hz: Probe centre frequency [Hz] (CW probes: 5–10 MHz).
        sample_rate_hz: Digitiser rate [Hz]; must exceed twice the upper band edge.
        duration_s: Record length [s]; sample i is at ``i / sample_rate_hz``.
        rng: Source of the electronic noise.
        bandwidth: −6 dB fractional bandwidth of the tone burst (0.6 = 60 %).
        couplant: Wedge/couplant acoustic properties.
        noise_rms: Standard deviation of the additive white noise, in units of the
            main-bang amplitude 1.
        reverberations: Number of extra wedge reverberations and material multiples.
        main_bang_amplitude: Amplitude of the transducer ringing at firing.
        beam_weights: Optional (K,) weights of K rays per probe position across the
            beam footprint (rows ``n·K … n·K+K−1`` of ``structure`` belong to scan n);
            the scan is their weighted coherent sum.
        chunk: Probe positions synthesised per FFT block (bounds memory).

    Returns:
        A-scans (N, S) with S = round(duration_s · sample_rate_hz).

    Raises:
        NdtSimError: For inconsistent shapes or a sample rate below Nyquist.
    """
    offset = np.asarray(couplant_offset_m, dtype=np.float64).reshape(-1)
    m = len(structure)
    if offset.shape[0] != m:
        raise NdtSimError(
            f"couplant_offset_m has {offset.shape[0]} values but the structure has {m} points",
            field="couplant_offset_m",
        )
    if not 0.05 <= bandwidth <= 1.5:
        raise NdtSimError(f"bandwidth must be in [0.05, 1.5], got {bandwidth}", field="bandwidth")
    f_hi = frequency_hz * (1.0 + 1.5 * bandwidth)
    if sample_rate_hz < 2.0 * f_hi:
        raise NdtSimError(
            f"sample_rate_hz={sample_rate_hz:g} is below twice the band edge {f_hi:g} Hz",
            field="sample_rate_hz",
        )
    if duration_s <= 0.0:
        raise NdtSimError(f"duration_s must be > 0, got {duration_s}", field="duration_s")
    if np.any(offset < 0.0) or not np.all(np.isfinite(offset)):
        raise NdtSimError("couplant_offset_m must be finite and >= 0", field="couplant_offset_m")
    if beam_weights is None:
        weights = np.ones(1)
    else:
        weights = np.asarray(beam_weights, dtype=np.float64).reshape(-1)
        if weights.size == 0 or m % weights.size != 0:
            raise NdtSimError(
                f"structure has {m} points, not a multiple of {weights.size} beam rays",
                field="beam_weights",
            )
    k_rays = weights.size
    n_scans = m // k_rays

    sigma_t = pulse_sigma_s(frequency_hz, bandwidth)
    n_samples = round(duration_s * sample_rate_hz)
    pad = int(np.ceil(12.0 * sigma_t * sample_rate_hz))
    n_fft = 1 << int(np.ceil(np.log2(n_samples + pad)))
    freqs = np.fft.rfftfreq(n_fft, 1.0 / sample_rate_hz)
    spectrum = (
        sample_rate_hz
        * sigma_t
        * np.sqrt(2.0 * np.pi)
        / 2.0
        * (
            np.exp(-2.0 * np.pi**2 * sigma_t**2 * (freqs - frequency_hz) ** 2)
            + np.exp(-2.0 * np.pi**2 * sigma_t**2 * (freqs + frequency_hz) ** 2)
        )
    )
    band = spectrum > 1e-7 * spectrum.max()
    f_band = freqs[band]
    p_band = spectrum[band]
    alpha_per_hz = structure.material.attenuation_db_per_m_mhz / 1e6 / _DB_PER_NEPER  # α = a_f·f
    df = float(freqs[1] - freqs[0])
    contiguous = bool(np.all(np.diff(np.flatnonzero(band)) == 1))

    echoes = _echo_list(
        structure, offset, couplant, reverberations, 4.0 * sigma_t, main_bang_amplitude
    )
    # Echoes past the record (plus their tail) would wrap around the FFT; drop them.
    t_max = n_samples / sample_rate_hz + 6.0 * sigma_t
    out = np.empty((n_scans, n_samples))
    full = np.zeros((min(chunk, n_scans), freqs.size), dtype=np.complex128)
    for start in range(0, n_scans, chunk):
        stop = min(start + chunk, n_scans)
        rows = slice(start * k_rays, stop * k_rays)
        n_blk = stop - start
        t0 = echoes.delay_s[:, rows]  # (E, n_blk·K)
        a = echoes.amplitude[:, rows] * (t0 <= t_max) * np.tile(weights, n_blk)
        # exp(-α(f)·L - 2πi·f·t0) = exp(-z·f), z = a_f·L + 2πi·t0 (α is linear in f).
        z = echoes.path_m[:, rows] * alpha_per_hz + 2j * np.pi * t0
        keep = np.flatnonzero(np.any(a != 0.0, axis=1))  # echoes present in this block
        z, a = z[keep], a[keep]
        if contiguous:
            # (E, n·K) → (n, E·K): every echo of every ray of one A-scan is one term.
            shape = (len(keep), n_blk, k_rays)
            z_s = z.reshape(shape).transpose(1, 0, 2).reshape(n_blk, -1)
            a_s = a.reshape(shape).transpose(1, 0, 2).reshape(n_blk, -1)
            acc = echo_spectra(z_s, a_s, float(f_band[0]), df, f_band.size)
        else:
            terms = np.exp(-z[..., None] * f_band) * a[..., None]  # (E, n·K, F)
            acc = terms.sum(axis=0).reshape(n_blk, k_rays, -1).sum(axis=1)
        block = full[: stop - start]
        block[:] = 0.0
        block[:, band] = acc * p_band
        out[start:stop] = np.fft.irfft(block, n=n_fft, axis=-1)[:, :n_samples]
    if noise_rms > 0.0:
        out += rng.normal(0.0, noise_rms, size=out.shape)
    return out


def beam_sample_points(
    beam_radius_m: float, *, rings: int = 2, per_ring: int = 6
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Ray offsets across a Gaussian beam footprint and their weights.

    The beam's pressure profile is ``exp(−r²/(2σ²))`` with σ = beam_radius_m / 2
    (the −6 dB radius ≈ 1.18 σ); rays are the centre plus ``rings`` rings.

    Args:
        beam_radius_m: Nominal beam radius at the part surface [m].
        rings: Number of rings around the central ray.
        per_ring: Rays on the first ring (ring j has j·per_ring).

    Returns:
        offsets_tcp: (K, 2) in-plane offsets in the tcp x-y plane [m].
        weights: (K,) non-negative weights summing to 1.
    """
    if beam_radius_m <= 0.0:
        raise NdtSimError(f"beam_radius_m must be > 0, got {beam_radius_m}", field="beam_radius_m")
    sigma = beam_radius_m / 2.0
    pts = [np.zeros((1, 2))]
    w = [np.ones(1)]
    for j in range(1, rings + 1):
        r = beam_radius_m * j / rings
        n = per_ring * j
        ang = 2.0 * np.pi * (np.arange(n) + 0.5 * (j % 2)) / n
        pts.append(np.stack([r * np.cos(ang), r * np.sin(ang)], axis=1))
        # Each ring stands for an annulus: weight = profile · annulus area / rays.
        area = np.pi * (
            (r + beam_radius_m / (2 * rings)) ** 2 - (r - beam_radius_m / (2 * rings)) ** 2
        )
        w.append(np.full(n, np.exp(-(r**2) / (2 * sigma**2)) * area / n))
    w[0] = w[0] * np.pi * (beam_radius_m / (2 * rings)) ** 2
    offsets = np.concatenate(pts)
    weights = np.concatenate(w)
    return offsets, weights / weights.sum()
