"""The tap model: contact force and microphone histories of an instrumented tap tester.

The sensor on a live pose is :class:`sim.ndt.SimTapTester` (:mod:`sim.ndt.tap_tester`).

Contact (thesis Eq. 6.1, Hsu's two-spring model): the tapper of mass m meets the
Hertz contact spring k_c in series with the local structural spring k_s,

    1/k = 1/k_c + 1/k_s,    τ = π·√(m/k),    F(t) = F0·sin(π t/τ) for 0 ≤ t ≤ τ,

with F0 = π·m·v/τ (impulse 2·m·v of an elastic rebound at impact speed v).

* k_c = 1.5·K^(2/3)·F_ref^(1/3), the tangent Hertz stiffness at F_ref of a sphere of
  radius R on the laminate, K = (4/3)·E/(1 − ν²)·√R.
* k_s is the centre stiffness of the struck skin layer (thickness h, bending
  stiffness D = E·h³/(12(1 − ν²))): a clamped disc of radius a, 16πD/a², in parallel
  with the plate on an elastic foundation k_f, 8·√(D·k_f). Over a defect the layer is
  the material above it (h = defect depth), free behind over a = defect_span/2; else
  it is the whole skin over a = bay_span/2, supported by the foam core
  (k_f = E_foam/core) or a stiffener (k_f = E/stiffener_depth), mixed by the
  stiffener fraction. Thinner or defective → softer → longer τ.

Sound: the microphone hears radiated pressure p = ρ0·A·ü/(2π r) of
* the local modes of that layer: axisymmetric clamped-disc modes
  ω_n² = (λ_n²/a²)²·D/(ρh) + k_f/(ρh), effective mass μ_n·ρ·h·π·a², radiating
  area β_n·π·a², damping ζ;
* a few global hull modes at fixed low frequencies with mode shapes
  cos(2π·x·u_g/λ_g + φ_g) over the tap position x;
each driven by F(t) (modal acceleration Ä_n(ω) = −ω²·F(ω)/(M_n(ω_n² − ω² + 2iζω_nω))),
delayed by the tapper-to-microphone travel, plus white noise on both channels.

Modal conversion (phenomenological, after the thesis' Fig. 6.4 and the rationale of
Eq. 6.9): the flexural wave the tap launches scatters where the depth of the struck
layer changes within its semi-locality. With the layer's flexural impedance
Z ∝ h^(3/2), the contrast is C = Σ_j w_j·|1.5·ln(h_j/h_0)| over ring points j around
the tap, and a fraction c = c_min + (c_max − c_min)·(1 − exp(−C/C_ref)) of the local
sound energy is re-radiated by a bank of modes spread log-uniformly over the audio
band (frequencies jittered per tap) instead of following the force. It encodes the
thesis' hypothesis rather than deriving it; with it off (``conversion_max =
conversion_min``) the plain modal model still gives q peaks over the defects in the
half-period window (quiet stiffened skin is dominated by the global modes, which look
like the force within 0.14 ms), but not in the full-period window.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sim.structure import DefectKind, LocalStructure

from .errors import NdtSimError

# Axisymmetric modes of a clamped circular plate: λ² and centre-point effective mass
# fraction μ (μ_1 = k_static/(ω_1²·ρhπa²) = 16π/λ_1⁴/π) and net-volume radiation β.
_LAMBDA_SQ = np.array([10.216, 39.771, 89.104, 158.18])
_MU = np.array([0.153, 0.20, 0.25, 0.30])
_BETA = np.array([1.0, 0.35, 0.2, 0.12])
_AIR_DENSITY = 1.2


@dataclass(frozen=True)
class TapperParams:
    """Tapper, structure-model and microphone parameters.

    The defaults are calibrated so a 15 mm GFRP skin on a 40 mm foam core gives
    τ ≈ 0.14 ms (the thesis' observed half-period).

    Attributes:
        mass_kg: Tapper mass m [kg].
        tip_radius_m: Tapper tip radius R [m].
        reference_force_n: Force at which the Hertz contact is linearised [N].
        impact_speed_m_s: Impact speed v [m/s].
        poisson: Poisson ratio ν of the laminate.
        foam_modulus_pa: Compressive modulus of the foam core [Pa].
        stiffener_depth_m: Depth of a stiffener web behind the skin [m].
        bay_span_m: Unsupported skin span between stiffeners [m].
        defect_span_m: Span of a defect's free layer [m] (LocalStructure has no size).
        modal_damping: Damping ratio ζ of the local modes.
        global_modes_hz: Frequencies of the global hull modes [Hz].
        global_wavelengths_m: Spatial wavelength of each global mode shape [m].
        global_modal_mass_kg: Effective mass of each global mode [kg].
        global_radiating_area_m2: Radiating area of each global mode [m²].
        global_damping: Damping ratio of the global modes.
        mic_distance_m: Microphone distance from the tap point [m].
        sound_speed_m_s: Speed of sound in air [m/s].
        force_noise_rms: Force sensor noise [N].
        sound_noise_rms: Microphone noise [Pa].
        stiffness_jitter: Relative standard deviation of k between taps (contact angle,
            couplant-free contact scatter).
        speed_jitter: Relative standard deviation of the impact speed.
        conversion_min: Converted energy fraction c on uniform structure.
        conversion_max: Converted energy fraction at infinite depth contrast.
        conversion_contrast: Contrast C_ref at which c reaches 63 % of its range.
        conversion_band_hz: Band of the modes that carry the converted energy [Hz].
        conversion_modes: Number of those modes.
    """

    mass_kg: float = 0.0136
    tip_radius_m: float = 0.005
    reference_force_n: float = 100.0
    impact_speed_m_s: float = 0.5
    poisson: float = 0.3
    foam_modulus_pa: float = 50e6
    stiffener_depth_m: float = 0.03
    bay_span_m: float = 0.16
    defect_span_m: float = 0.10
    modal_damping: float = 0.03
    global_modes_hz: tuple[float, ...] = (140.0, 310.0, 560.0, 910.0)
    global_wavelengths_m: tuple[float, ...] = (3.2, 1.9, 1.3, 0.9)
    global_modal_mass_kg: float = 30.0
    global_radiating_area_m2: float = 5.0
    global_damping: float = 0.01
    mic_distance_m: float = 0.01
    sound_speed_m_s: float = 343.0
    force_noise_rms: float = 0.5
    sound_noise_rms: float = 0.05
    stiffness_jitter: float = 0.01
    speed_jitter: float = 0.05
    conversion_min: float = 0.05
    conversion_max: float = 0.9
    conversion_contrast: float = 1.0
    conversion_band_hz: tuple[float, float] = (2e3, 40e3)
    conversion_modes: int = 24


@dataclass(frozen=True)
class TapSignals:
    """Force and sound histories of N taps on a common time base.

    Attributes:
        t_s: (S,) sample times from first contact [s].
        force_n: (N, S) contact force [N].
        sound: (N, S) microphone pressure [Pa].
        contact_time_s: (N,) the model's contact time τ [s] (ground truth).
        stiffness_n_m: (N,) the model's effective contact stiffness k [N/m].
    """

    t_s: NDArray[np.float64]
    force_n: NDArray[np.float64]
    sound: NDArray[np.float64]
    contact_time_s: NDArray[np.float64]
    stiffness_n_m: NDArray[np.float64]


@dataclass(frozen=True)
class _Layer:
    thickness_m: NDArray[np.float64]
    radius_m: NDArray[np.float64]
    foundation_n_m3: NDArray[np.float64]


def _struck_layer(structure: LocalStructure, p: TapperParams) -> _Layer:
    e = structure.material.youngs_modulus_pa
    kind = structure.defect_kind.astype(np.int64)
    depth = structure.defect_depth_m
    defect = (kind != int(DefectKind.none)) & np.isfinite(depth)
    h = np.where(
        defect,
        np.minimum(np.nan_to_num(depth, nan=np.inf), structure.thickness_m),
        structure.thickness_m,
    )
    s = np.clip(structure.stiffener, 0.0, 1.0)
    core = structure.core_thickness_m
    with np.errstate(divide="ignore"):
        k_core = np.where(core > 0.0, p.foam_modulus_pa / np.where(core > 0, core, 1.0), 0.0)
    k_f = s * e / p.stiffener_depth_m + (1.0 - s) * k_core
    k_f = np.where(defect, 0.0, k_f)
    a = np.where(defect, p.defect_span_m / 2.0, p.bay_span_m / 2.0)
    return _Layer(h, a, k_f)


def structural_stiffness(structure: LocalStructure, params: TapperParams) -> NDArray[np.float64]:
    """Local structural spring k_s (N,) [N/m] under each point (module docstring)."""
    layer = _struck_layer(structure, params)
    e = structure.material.youngs_modulus_pa
    d = e * layer.thickness_m**3 / (12.0 * (1.0 - params.poisson**2))
    return 16.0 * np.pi * d / layer.radius_m**2 + 8.0 * np.sqrt(d * layer.foundation_n_m3)


def hertz_stiffness(structure: LocalStructure, params: TapperParams) -> float:
    """Tangent Hertz contact stiffness k_c [N/m] at the reference force."""
    e_star = structure.material.youngs_modulus_pa / (1.0 - params.poisson**2)
    k_h = 4.0 / 3.0 * e_star * np.sqrt(params.tip_radius_m)
    return float(1.5 * k_h ** (2.0 / 3.0) * params.reference_force_n ** (1.0 / 3.0))


def contact_stiffness(structure: LocalStructure, params: TapperParams) -> NDArray[np.float64]:
    """Effective spring k (N,) [N/m]: Hertz contact in series with the structure."""
    k_c = hertz_stiffness(structure, params)
    k_s = structural_stiffness(structure, params)
    return 1.0 / (1.0 / k_c + 1.0 / k_s)


def contact_time(stiffness_n_m: NDArray[np.float64], mass_kg: float) -> NDArray[np.float64]:
    """Eq. 6.1, τ = π·√(m/k) [s]."""
    return np.pi * np.sqrt(mass_kg / np.asarray(stiffness_n_m, dtype=np.float64))


def _local_modes(
    structure: LocalStructure, p: TapperParams
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Angular frequency, effective mass and radiating area, each (N, 4)."""
    layer = _struck_layer(structure, p)
    mat = structure.material
    d = mat.youngs_modulus_pa * layer.thickness_m**3 / (12.0 * (1.0 - p.poisson**2))
    rho_h = mat.density_kg_m3 * layer.thickness_m
    a = layer.radius_m
    w2 = (_LAMBDA_SQ[None, :] / a[:, None] ** 2) ** 2 * (d / rho_h)[:, None] + (
        layer.foundation_n_m3 / rho_h
    )[:, None]
    area = np.pi * a**2
    mass = _MU[None, :] * (rho_h * area)[:, None]
    return np.sqrt(w2), mass, _BETA[None, :] * area[:, None]


def synthesize_taps(
    structure: LocalStructure,
    *,
    params: TapperParams,
    sample_rate_hz: float,
    duration_s: float,
    rng: np.random.Generator,
    positions_m: NDArray[np.float64] | None = None,
    footprint_weights: NDArray[np.float64] | None = None,
    semilocal: LocalStructure | None = None,
    semilocal_weights: NDArray[np.float64] | None = None,
) -> TapSignals:
    """Force and microphone histories of N taps.

    Args:
        structure: Structure under each tap, N points, or N·K with ``footprint_weights``
            (rows n·K … n·K+K−1 are the footprint of tap n).
        params: Tapper and model parameters.
        sample_rate_hz: Sampling rate of both channels [Hz].
        duration_s: Record length from first contact [s].
        rng: Noise and jitter source.
        positions_m: Optional (N, 3) tap positions (any fixed frame of the part) for
            the global mode shapes; default all at the origin.
        footprint_weights: Optional (K,) weights of the K footprint points per tap.
        semilocal: Optional structure at J ring points around each tap (N·J rows,
            tap-major) for the modal-conversion contrast; none = no contrast.
        semilocal_weights: (J,) weights of the ring points (default equal).

    Returns:
        :class:`TapSignals`.

    Raises:
        NdtSimError: On inconsistent shapes or a record shorter than the contact.
    """
    m_pts = len(structure)
    w_fp = np.ones(1) if footprint_weights is None else np.asarray(footprint_weights, float)
    k_fp = w_fp.size
    if k_fp == 0 or m_pts % k_fp:
        raise NdtSimError(
            f"structure has {m_pts} points, not a multiple of {k_fp} footprint points",
            field="footprint_weights",
        )
    w_fp = w_fp / w_fp.sum()
    n = m_pts // k_fp
    if positions_m is None:
        pos = np.zeros((n, 3))
    else:
        pos = np.asarray(positions_m, dtype=np.float64).reshape(-1, 3)
        if pos.shape[0] != n:
            raise NdtSimError(
                f"positions_m has {pos.shape[0]} rows for {n} taps", field="positions_m"
            )

    # The footprint's springs act in parallel.
    k_pts = contact_stiffness(structure, params).reshape(n, k_fp)
    k_true = k_pts @ w_fp
    k = k_true * np.exp(params.stiffness_jitter * rng.standard_normal(n))
    tau = contact_time(k, params.mass_kg)
    v = params.impact_speed_m_s * np.exp(params.speed_jitter * rng.standard_normal(n))
    f0 = np.pi * params.mass_kg * v / tau

    n_s = round(duration_s * sample_rate_hz)
    if n_s / sample_rate_hz <= float(tau.max()):
        raise NdtSimError(
            f"duration_s={duration_s:g} is shorter than the longest contact {tau.max():g} s",
            field="duration_s",
        )
    t = np.arange(n_s) / sample_rate_hz
    force = np.where(
        t[None, :] <= tau[:, None], f0[:, None] * np.sin(np.pi * t[None, :] / tau[:, None]), 0.0
    )
    force = np.maximum(force, 0.0)

    n_fft = 2 * n_s
    omega = 2.0 * np.pi * np.fft.rfftfreq(n_fft, 1.0 / sample_rate_hz)
    f_spec = np.fft.rfft(force, n=n_fft, axis=-1)

    # Local modes: every footprint point rings with its own layer's modes.
    w_n, m_n, a_n = _local_modes(structure, params)
    zeta = params.modal_damping
    gain = np.zeros((n, omega.size), dtype=np.complex128)
    w_n = w_n.reshape(n, k_fp, -1)
    m_n = m_n.reshape(n, k_fp, -1)
    a_n = a_n.reshape(n, k_fp, -1)
    for j in range(k_fp):
        for mode in range(w_n.shape[2]):
            wn = w_n[:, j, mode][:, None]
            den = m_n[:, j, mode][:, None] * (
                wn**2 - omega[None, :] ** 2 + 2j * zeta * wn * omega[None, :]
            )
            gain += w_fp[j] * a_n[:, j, mode][:, None] * (-(omega[None, :] ** 2)) / den

    for g, (f_g, lam) in enumerate(
        zip(params.global_modes_hz, params.global_wavelengths_m, strict=True)
    ):
        ang = 2.0 * np.pi * g / max(1, len(params.global_modes_hz)) + 0.7 * g
        u = np.array([np.cos(ang), np.sin(ang), 0.0])
        phi = np.cos(2.0 * np.pi * (pos @ u) / lam + 1.3 * g)
        wg = 2.0 * np.pi * f_g
        den = params.global_modal_mass_kg * (
            wg**2 - omega**2 + 2j * params.global_damping * wg * omega
        )
        gain += (phi**2)[:, None] * (params.global_radiating_area_m2 * (-(omega**2)) / den)[None, :]

    delay = params.mic_distance_m / params.sound_speed_m_s
    radiation = _AIR_DENSITY / (2.0 * np.pi * params.mic_distance_m)
    shift = np.exp(-1j * omega * delay)[None, :]
    sound = np.fft.irfft(radiation * gain * f_spec * shift, n=n_fft, axis=-1)[:, :n_s]

    c = conversion_fraction(
        structure,
        params,
        footprint_weights=w_fp,
        semilocal=semilocal,
        semilocal_weights=semilocal_weights,
    )
    if np.any(c > 0.0):
        # The scattered field is a diffuse sum of freely ringing modes, phases random
        # per tap: its spectrum does not follow the force's.
        lo, hi = params.conversion_band_hz
        bank = np.geomspace(lo, hi, params.conversion_modes)
        wb = 2.0 * np.pi * bank[None, :] * np.exp(0.1 * rng.standard_normal((n, bank.size)))
        phase = rng.uniform(0.0, 2.0 * np.pi, (n, bank.size))
        t_d = np.clip(t - delay, 0.0, None)[None, :]
        s_conv = np.zeros_like(sound)
        for b in range(bank.size):
            w_b = wb[:, b : b + 1]
            s_conv += np.exp(-params.modal_damping * w_b * t_d) * np.sin(
                w_b * t_d + phase[:, b : b + 1]
            )
        s_conv *= t[None, :] >= delay
        e_loc = np.sum(sound**2, axis=1)
        e_conv = np.sum(s_conv**2, axis=1)
        scale = np.sqrt(c / (1.0 - c) * e_loc / np.where(e_conv > 0, e_conv, 1.0))
        sound = np.sqrt(1.0 - c)[:, None] * (sound + scale[:, None] * s_conv)

    force = force + params.force_noise_rms * rng.standard_normal(force.shape)
    sound = sound + params.sound_noise_rms * rng.standard_normal(sound.shape)
    return TapSignals(t_s=t, force_n=force, sound=sound, contact_time_s=tau, stiffness_n_m=k)


def conversion_fraction(
    structure: LocalStructure,
    params: TapperParams,
    *,
    footprint_weights: NDArray[np.float64] | None = None,
    semilocal: LocalStructure | None = None,
    semilocal_weights: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """Converted sound-energy fraction c (N,) from the semi-local depth contrast."""
    w_fp = np.ones(1) if footprint_weights is None else np.asarray(footprint_weights, float)
    n = len(structure) // w_fp.size
    if semilocal is None:
        return np.full(n, params.conversion_min)
    if len(semilocal) % n:
        raise NdtSimError(
            f"semilocal has {len(semilocal)} points, not a multiple of {n} taps",
            field="semilocal",
        )
    j = len(semilocal) // n
    w_sl = (
        np.full(j, 1.0 / j) if semilocal_weights is None else np.asarray(semilocal_weights, float)
    )
    if w_sl.size != j:
        raise NdtSimError(
            f"semilocal_weights has {w_sl.size} values for {j} ring points",
            field="semilocal_weights",
        )
    w_sl = w_sl / w_sl.sum()
    log_h0 = np.log(_struck_layer(structure, params).thickness_m).reshape(n, -1) @ (
        w_fp / w_fp.sum()
    )
    log_hj = np.log(_struck_layer(semilocal, params).thickness_m).reshape(n, j)
    contrast = np.abs(1.5 * (log_hj - log_h0[:, None])) @ w_sl
    span = params.conversion_max - params.conversion_min
    c: NDArray[np.float64] = params.conversion_min + span * (
        1.0 - np.exp(-contrast / params.conversion_contrast)
    )
    return c


__all__ = [
    "TapSignals",
    "TapperParams",
    "contact_stiffness",
    "contact_time",
    "conversion_fraction",
    "hertz_stiffness",
    "structural_stiffness",
    "synthesize_taps",
]
