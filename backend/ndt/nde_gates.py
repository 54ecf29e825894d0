"""The gates of a scan's C-scans, as the Open NDE gate process describes them.

The reconstruction (``backend.reconstruction.ut_maps``) gates each A-scan with rules whose
windows depend on the scan itself (the median front-wall and back-wall times); the C-scans
of a scan directory do not record them, so :func:`gate_layout` finds them again from the
A-scans with the same rules and :func:`gates_document` writes them as gates I (front wall),
A (defect), B (back wall) and C (first echo).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from .gates import gate


@dataclass(frozen=True)
class GateSettings:
    """The gate rules of the scan's C-scans (the defaults of the reconstruction's
    ``UtGateConfig``, which the C-scans of a scan directory are made with).

    Attributes:
        search_start_s: Front-wall search start [s] (skips the main bang).
        guard_s: Gap kept after the front wall and before the back wall [s].
        max_depth_s: Longest interval after the front wall searched for the back wall [s].
    """

    search_start_s: float = 2e-6
    guard_s: float = 0.6e-6
    max_depth_s: float = 12e-6


class GateLayout(NamedTuple):
    """Where the gates of a scan lie (medians over its A-scans).

    Attributes:
        record_s: A-scan record length [s].
        front_wall_s: Median front-wall time from firing [s].
        front_wall_peak: Median largest envelope value in the front-wall search window.
        backwall_end_s: End of the back-wall gate after the front wall [s].
        backwall_s: Median back-wall time after the front wall [s].
        backwall_amplitude: Median back-wall envelope peak.
    """

    record_s: float
    front_wall_s: float
    front_wall_peak: float
    backwall_end_s: float
    backwall_s: float
    backwall_amplitude: float


def _median(x: np.ndarray, default: float) -> float:
    return float(np.nanmedian(x)) if np.any(np.isfinite(x)) else default


def gate_layout(
    samples: ArrayLike,
    sample_rate_hz: float,
    settings: GateSettings | None = None,
    *,
    chunk: int = 1024,
) -> GateLayout:
    """Gate positions of a scan, found as the reconstruction finds them.

    Args:
        samples: (M, S) A-scans.
        sample_rate_hz: Sampling rate [Hz].
        settings: Gate rules.
        chunk: A-scans enveloped at a time (bounds the memory of long scans).

    Returns:
        :class:`GateLayout`.
    """
    c = settings or GateSettings()
    x = np.asarray(samples)
    fs = float(sample_rate_hz)
    record = x.shape[1] / fs
    t_fw, peak = [], []
    for i in range(0, x.shape[0], chunk):
        xi = x[i : i + chunk]
        p = gate(xi, c.search_start_s, record, sample_rate_hz=fs, mode="peak").amplitude
        fw = gate(xi, c.search_start_s, record, sample_rate_hz=fs, mode="first", threshold=0.5 * p)
        t_fw.append(fw.time_of_flight_s)
        peak.append(p)
    fw_s = np.concatenate(t_fw)
    fw_med = _median(fw_s, 0.0)
    end = min(c.max_depth_s, 0.9 * fw_med) if fw_med > 0 else c.max_depth_s
    bw_t, bw_a = [], []
    for i in range(0, x.shape[0], chunk):
        bw = gate(
            x[i : i + chunk],
            c.guard_s,
            end,
            sample_rate_hz=fs,
            trigger_s=fw_s[i : i + chunk],
            mode="peak",
        )
        bw_t.append(bw.time_of_flight_s)
        bw_a.append(bw.amplitude)
    return GateLayout(
        record_s=record,
        front_wall_s=fw_med,
        front_wall_peak=_median(np.concatenate(peak), 0.0),
        backwall_end_s=end,
        backwall_s=_median(np.concatenate(bw_t), end),
        backwall_amplitude=_median(np.concatenate(bw_a), 0.0),
    )


def gates_document(
    layout: GateLayout, settings: GateSettings, full_scale: float
) -> list[dict[str, Any]]:
    """The ``ultrasonicGates`` of the gate process: I (front wall, on the pulse), then A, B
    and C synchronised on I's echo; thresholds in percent of ``full_scale``."""
    g = settings.guard_s
    relative = {"mode": "GateRelative", "triggeringEvent": "Peak", "gateId": 0}
    defect_end = max(layout.backwall_s - g, 2.0 * g)
    pct = 100.0 / full_scale

    def item(gid: int, name: str, start: float, length: float, thr: float) -> dict[str, Any]:
        return {
            "id": gid,
            "name": name,
            "start": start,
            "length": max(length, 1e-9),
            "threshold": thr,
            "thresholdPolarity": "Absolute",
            "synchronization": relative if gid else {"mode": "Pulse"},
        }

    return [
        item(
            0,
            "I front wall: first envelope echo above 50 % of each A-scan's window peak",
            settings.search_start_s,
            layout.record_s - settings.search_start_s,
            0.5 * layout.front_wall_peak * pct,
        ),
        item(1, "A defect gate: peak of the envelope", g, defect_end - g, 0.0),
        item(2, "B back wall: peak of the envelope", g, layout.backwall_end_s - g, 0.0),
        item(
            3,
            "C first echo after the front wall above half the median back wall",
            g,
            layout.backwall_s,
            max(0.5 * layout.backwall_amplitude, 1e-6) * pct,
        ),
    ]
