"""UT gates on A-scans: Hilbert-envelope peaks, interface-triggered gates, depths.

Conventions: A-scans are an (N, S) float array, sample i at ``t = i / fs`` after
firing. A gate is a time window; with ``trigger_s`` (N,) it follows the front-wall
echo of each scan (interface-triggered) and its times are relative to the trigger.
Times of flight are the sub-sample-interpolated peak of the envelope of the echo.
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import NdtError


class GateResult(NamedTuple):
    """Per-scan gate readings.

    Attributes:
        amplitude: (N,) envelope peak amplitude of the gated echo (in "first" mode with
            no echo above threshold: the largest envelope value in the gate).
        time_of_flight_s: (N,) time of that peak [s], from firing, or from the trigger
            for interface-triggered gates; NaN where no echo crossed the threshold.
    """

    amplitude: NDArray[np.float64]
    time_of_flight_s: NDArray[np.float64]


def _as_scans(ascans: ArrayLike) -> NDArray[np.float64]:
    x = np.asarray(ascans, dtype=np.float64)
    if x.ndim == 1:
        x = x[None, :]
    if x.ndim != 2 or x.shape[1] < 4:
        raise NdtError(
            f"ascans must have shape (N, S) with S >= 4, got {np.shape(ascans)}", field="ascans"
        )
    return x


def envelope(ascans: ArrayLike) -> NDArray[np.float64]:
    """Hilbert envelope |x + i·H{x}| of each A-scan.

    Args:
        ascans: (N, S) or (S,) samples.

    Returns:
        (N, S) envelope.
    """
    x = _as_scans(ascans)
    n = x.shape[1]
    spec = np.fft.fft(x, axis=-1)
    h = np.zeros(n)
    h[0] = 1.0
    if n % 2 == 0:
        h[n // 2] = 1.0
        h[1 : n // 2] = 2.0
    else:
        h[1 : (n + 1) // 2] = 2.0
    return np.abs(np.fft.ifft(spec * h, axis=-1))


def _interpolate_peak(
    env: NDArray[np.float64], idx: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Parabolic sub-sample peak through samples idx−1, idx, idx+1 of each row."""
    n = env.shape[1]
    rows = np.arange(env.shape[0])
    i = np.clip(idx, 1, n - 2)
    y0 = env[rows, i - 1]
    y1 = env[rows, i]
    y2 = env[rows, i + 1]
    denom = y0 - 2.0 * y1 + y2
    with np.errstate(divide="ignore", invalid="ignore"):
        delta = np.where(denom < 0.0, 0.5 * (y0 - y2) / denom, 0.0)
    delta = np.clip(delta, -0.5, 0.5)
    delta = np.where(idx == i, delta, 0.0)
    amp = np.where(idx == i, y1 - 0.25 * (y0 - y2) * delta, env[rows, idx])
    return (idx + delta).astype(np.float64), np.asarray(amp, dtype=np.float64)


def gate(
    ascans: ArrayLike,
    start_s: float,
    end_s: float,
    *,
    sample_rate_hz: float,
    trigger_s: ArrayLike | None = None,
    mode: Literal["peak", "first"] = "peak",
    threshold: float | ArrayLike | None = None,
) -> GateResult:
    """Read one gate of each A-scan.

    Args:
        ascans: (N, S) A-scans.
        start_s: Gate start [s] (after firing, or after the trigger).
        end_s: Gate end [s], > start_s.
        sample_rate_hz: Sampling rate of the A-scans [Hz].
        trigger_s: Optional (N,) trigger times [s] (the front-wall TOF) that the gate
            follows; NaN triggers give NaN results.
        mode: ``"peak"``: the largest envelope peak in the gate. ``"first"``: the first
            echo whose envelope crosses ``threshold``, read at that echo's peak.
        threshold: Envelope threshold for ``"first"`` (scalar or (N,)); required there.
            The echo extends while the envelope stays above half of it.

    Returns:
        :class:`GateResult` with (N,) amplitude and time of flight.

    Raises:
        NdtError: On bad shapes, an empty gate or a missing threshold.
    """
    if not end_s > start_s:
        raise NdtError(f"gate end_s={end_s} must be > start_s={start_s}", field="end_s")
    if sample_rate_hz <= 0.0:
        raise NdtError(f"sample_rate_hz must be > 0, got {sample_rate_hz}", field="sample_rate_hz")
    env = envelope(ascans)
    n, s = env.shape
    if trigger_s is None:
        trig = np.zeros(n)
    else:
        trig = np.asarray(trigger_s, dtype=np.float64).reshape(-1)
        if trig.shape[0] != n:
            raise NdtError(
                f"trigger_s has {trig.shape[0]} values for {n} A-scans", field="trigger_s"
            )
    t = np.arange(s) / sample_rate_hz
    valid_trig = np.isfinite(trig)
    lo = np.where(valid_trig, trig, 0.0) + start_s
    hi = np.where(valid_trig, trig, 0.0) + end_s
    inside = (t[None, :] >= lo[:, None]) & (t[None, :] <= hi[:, None]) & valid_trig[:, None]
    nonempty = inside.any(axis=1)
    masked = np.where(inside, env, -np.inf)
    peak_idx = np.argmax(masked, axis=1)
    gate_max = np.where(nonempty, masked[np.arange(n), peak_idx], np.nan)

    if mode == "peak":
        idx = peak_idx
        found = nonempty
    elif mode == "first":
        if threshold is None:
            raise NdtError("mode='first' needs a threshold", field="threshold")
        thr = np.broadcast_to(np.asarray(threshold, dtype=np.float64), (n,))
        above = inside & (env >= thr[:, None])
        found = above.any(axis=1)
        first = np.argmax(above, axis=1)
        # The echo is the run of samples above half the threshold (hysteresis, so
        # noise at the crossing cannot split it) that holds the first crossing.
        held = inside & (env >= 0.5 * thr[:, None])
        run_id = np.cumsum(~held, axis=1)
        lobe = held & (run_id == run_id[np.arange(n), first][:, None])
        idx = np.argmax(np.where(lobe, env, -np.inf), axis=1)
    else:
        raise NdtError(f"mode must be 'peak' or 'first', got {mode!r}", field="mode")

    pos, amp = _interpolate_peak(env, idx.astype(np.int64))
    tof = pos / sample_rate_hz - np.where(valid_trig, trig, 0.0)
    tof = np.where(found, tof, np.nan)
    amplitude = np.where(found, amp, gate_max)
    return GateResult(amplitude=amplitude, time_of_flight_s=tof)


def front_wall(
    ascans: ArrayLike,
    *,
    sample_rate_hz: float,
    search_start_s: float = 2e-6,
    search_end_s: float | None = None,
    threshold: float | None = None,
    relative_threshold: float = 0.5,
) -> GateResult:
    """Find the front-wall (interface) echo: the first echo in the search window.

    Args:
        ascans: (N, S) A-scans.
        sample_rate_hz: Sampling rate [Hz].
        search_start_s: Start of the search [s]; skips the main bang.
        search_end_s: End of the search [s]; default the record end. Keep it before
            the first wedge reverberation (twice the front-wall time).
        threshold: Absolute envelope threshold; default ``relative_threshold`` times
            each scan's largest envelope value in the window.
        relative_threshold: Fraction of the window maximum used without ``threshold``.

    Returns:
        :class:`GateResult`; ``time_of_flight_s`` is from firing.
    """
    x = _as_scans(ascans)
    end = x.shape[1] / sample_rate_hz if search_end_s is None else search_end_s
    if threshold is None:
        peak = gate(x, search_start_s, end, sample_rate_hz=sample_rate_hz, mode="peak")
        thr: float | NDArray[np.float64] = relative_threshold * peak.amplitude
    else:
        thr = threshold
    return gate(x, search_start_s, end, sample_rate_hz=sample_rate_hz, mode="first", threshold=thr)


def probe_offset_m(
    front_wall_tof_s: ArrayLike, *, couplant_velocity_m_s: float = 1480.0, delay_path_m: float = 0.0
) -> NDArray[np.float64]:
    """Probe–surface offset from the front-wall time of flight.

    ``o = c_w · t_fw / 2 − delay_path_m``: with ``delay_path_m`` the fixed wedge delay
    line this is the couplant film (the thesis' probe offset); with 0 the whole path.

    Args:
        front_wall_tof_s: (N,) front-wall times from firing [s].
        couplant_velocity_m_s: Velocity in the wedge/couplant [m/s].
        delay_path_m: Fixed delay-line length to subtract [m].

    Returns:
        (N,) offsets [m].
    """
    t = np.asarray(front_wall_tof_s, dtype=np.float64)
    return couplant_velocity_m_s * t / 2.0 - delay_path_m


def depth_from_tof(delta_t_s: ArrayLike, *, velocity_m_s: float) -> NDArray[np.float64]:
    """Reflector depth below the front wall, ``d = v·Δt/2``.

    Args:
        delta_t_s: (N,) time between the front-wall echo and the echo [s].
        velocity_m_s: Longitudinal velocity of the laminate [m/s].

    Returns:
        (N,) depths [m].
    """
    return velocity_m_s * np.asarray(delta_t_s, dtype=np.float64) / 2.0
