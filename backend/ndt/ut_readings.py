"""A scan's A-scans through its gate set: offset, calibrated amplitudes, depth, thickness.

Per A-scan, with a resolved :class:`~backend.ndt.ut_gates.GateSet`:

* interface gate → front-wall time ``t_fw`` → probe–surface offset ``c_w·t_fw/2 − delay``;
* back-wall gate (interface-triggered, peak) → back-wall time and amplitude;
* defect gate (peak) → the largest echo between front and back wall;
* thickness gate (first echo above its threshold) → ``Δt`` → depth of the shallowest
  reflector ``v·Δt/2`` with the material's velocity: the remaining wall over a
  back-drilled region, the sound laminate over a delamination, the thickness elsewhere.

Amplitudes are in % FSH at the set's gain (raw envelope 1.0 = 100 % FSH at 0 dB).
"""

from __future__ import annotations

from dataclasses import replace
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from backend.core.arrays import F64

from .errors import NdtError
from .gates import GateResult, gate, probe_offset_m
from .ut_gates import Gate, GateSet, calibrated_gain_db, check_gate, gain_to_fsh

CHUNK = 1024
"""A-scans enveloped at a time (bounds the memory of long scans)."""


class UtReadings(NamedTuple):
    """Per A-scan gate values (all (M,)); NaN where a gate found no echo.

    Attributes:
        offset_m: Probe–surface (couplant) offset [m].
        front_wall_s: Front-wall time from firing [s].
        backwall_s: Back-wall time after the front wall [s].
        backwall_fsh: Back-wall echo [% FSH].
        defect_fsh: Largest echo in the defect gate [% FSH].
        first_echo_s: First echo above the thickness gate's threshold, after the front wall [s].
        thickness_m: Depth of that echo, ``v·Δt/2`` [m].
        backwall_raw: Back-wall envelope peak (raw).
        defect_raw: Defect-gate envelope peak (raw).
    """

    offset_m: F64
    front_wall_s: F64
    backwall_s: F64
    backwall_fsh: F64
    defect_fsh: F64
    first_echo_s: F64
    thickness_m: F64
    backwall_raw: F64
    defect_raw: F64


def _chunked(
    x: np.ndarray, g: Gate, fs: float, *, trigger: F64 | None, mode: str, thr: float | F64 | None
) -> GateResult:
    amp, tof = [], []
    for i in range(0, x.shape[0], CHUNK):
        t_i = None if trigger is None else trigger[i : i + CHUNK]
        th = thr[i : i + CHUNK] if isinstance(thr, np.ndarray) else thr
        r = gate(
            x[i : i + CHUNK],
            g.start_s,
            g.end_s,
            sample_rate_hz=fs,
            trigger_s=t_i,
            mode="first" if mode == "first" else "peak",
            threshold=th,
        )
        amp.append(r.amplitude)
        tof.append(r.time_of_flight_s)
    return GateResult(np.concatenate(amp), np.concatenate(tof))


def _median(x: F64, default: float) -> float:
    return float(np.nanmedian(x)) if np.any(np.isfinite(x)) else default


def read_ascans(
    samples: ArrayLike,
    sample_rate_hz: float,
    gates: GateSet | None = None,
    *,
    velocity_m_s: float | None,
    couplant_velocity_m_s: float = 1480.0,
    delay_path_m: float = 0.010,
) -> tuple[UtReadings, GateSet]:
    """Gate A-scans (M, S) and return the readings and the resolved gate set.

    Args:
        samples: (M, S) A-scans, M ≥ 1.
        sample_rate_hz: Sampling rate [Hz].
        gates: Gate set; ``None`` gates and gain are resolved from the A-scans.
        velocity_m_s: Longitudinal velocity of the laminate [m/s] (``material(...)``);
            ``None``: no thickness (NaN), the material is not known.
        couplant_velocity_m_s: Velocity in the wedge/couplant [m/s].
        delay_path_m: Water-equivalent wedge delay line [m] (subtracted from the offset).

    Raises:
        NdtError: A gate outside the A-scan window, no front wall found, a bad velocity.
    """
    x = np.asarray(samples)
    if x.ndim != 2 or x.shape[0] == 0 or x.shape[1] < 4:
        raise NdtError(
            f"samples must be (M, S) with M >= 1, S >= 4, got {x.shape}", field="samples"
        )
    if velocity_m_s is not None and not velocity_m_s > 0.0:
        raise NdtError(f"velocity_m_s must be > 0, got {velocity_m_s}", field="velocity_m_s")
    gs = gates or GateSet()
    fs = float(sample_rate_hz)
    record = x.shape[1] / fs
    ifg = gs.interface or Gate(gs.search_start_s, record - gs.search_start_s, 0.5)
    check_gate("interface", ifg, record_s=record, triggered=False)
    peak = _chunked(x, ifg, fs, trigger=None, mode="peak", thr=None)
    if ifg.threshold is None:
        t_fw = peak.time_of_flight_s
    else:
        thr = ifg.threshold * peak.amplitude
        t_fw = _chunked(x, ifg, fs, trigger=None, mode="first", thr=thr).time_of_flight_s
    fw_med = _median(t_fw, float("nan"))
    if not np.isfinite(fw_med):
        raise NdtError("no front-wall echo found in the interface gate", field="gates.interface")
    bwg = gs.backwall or Gate(
        gs.guard_s, min(gs.max_depth_s, 0.9 * fw_med, record - fw_med) - gs.guard_s
    )
    check_gate("backwall", bwg, record_s=record, trigger_s=fw_med)
    if bwg.threshold is not None:
        raise NdtError(
            "the backwall gate reads the largest echo; give it no threshold",
            field="gates.backwall.threshold",
        )
    bw = _chunked(x, bwg, fs, trigger=t_fw, mode="peak", thr=None)
    bw_med = _median(bw.time_of_flight_s, bwg.end_s)
    if gs.gain_db is not None:
        gain, ref_amp = gs.gain_db, gs.reference_amplitude
    else:
        if gs.reference == "reflector":
            if gs.reference_amplitude is None:
                raise NdtError(
                    "reference 'reflector' needs reference_amplitude (the reflector's raw echo)",
                    field="gates.reference_amplitude",
                )
            ref_amp = gs.reference_amplitude
        elif gs.reference == "frontwall":
            ref_amp = _median(peak.amplitude, 0.0)
        else:
            ref_amp = _median(bw.amplitude, 0.0)
        gain = calibrated_gain_db(float(ref_amp), gs.reference_fsh)
    bw_fsh = gain_to_fsh(bw.amplitude, gain)
    dg = gs.defect or Gate(
        gs.guard_s, max(bw_med - 2.0 * gs.guard_s, gs.guard_s), 0.5 * gs.reference_fsh
    )
    check_gate("defect", dg, record_s=record, trigger_s=fw_med)
    defect = _chunked(x, dg, fs, trigger=t_fw, mode="peak", thr=None)
    tg = gs.thickness or Gate(gs.guard_s, bw_med, max(0.5 * _median(bw_fsh, 0.0), 1e-4))
    check_gate("thickness", tg, record_s=record, trigger_s=fw_med)
    raw_thr = None if tg.threshold is None else tg.threshold / float(gain_to_fsh(1.0, gain))
    first = _chunked(
        x, tg, fs, trigger=t_fw, mode="peak" if raw_thr is None else "first", thr=raw_thr
    )
    offset = probe_offset_m(
        t_fw, couplant_velocity_m_s=couplant_velocity_m_s, delay_path_m=delay_path_m
    )
    resolved = replace(
        gs,
        interface=ifg,
        backwall=bwg,
        defect=dg,
        thickness=tg,
        gain_db=float(gain),
        reference_amplitude=None if ref_amp is None else float(ref_amp),
    )
    readings = UtReadings(
        offset_m=np.asarray(offset, dtype=np.float64),
        front_wall_s=np.asarray(t_fw, dtype=np.float64),
        backwall_s=bw.time_of_flight_s,
        backwall_fsh=bw_fsh,
        defect_fsh=gain_to_fsh(defect.amplitude, gain),
        first_echo_s=first.time_of_flight_s,
        thickness_m=(
            np.full(len(x), np.nan)
            if velocity_m_s is None
            else velocity_m_s * first.time_of_flight_s / 2.0
        ),
        backwall_raw=bw.amplitude,
        defect_raw=defect.amplitude,
    )
    return readings, resolved
