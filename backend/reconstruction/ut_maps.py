"""UT gates along a scan → probe offset, amplitude and TOF values → C-scan grids.

Gates (``backend.ndt.gates``), per A-scan:

* front wall: the first echo after ``search_start_s`` reaching half the window maximum;
  its time gives the probe–surface (couplant) offset ``c_w·t_fw/2 − delay_path``;
* back wall: the largest echo in an interface-triggered gate after the front wall;
* defect gate: interface-triggered, from just after the front wall to just before the
  median back wall; its peak amplitude maps delaminations;
* first echo: the time (after the front wall) of the first echo above half the median
  back-wall amplitude — the depth of the shallowest reflector.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from backend.core.arrays import F64
from backend.ndt import CScanGrid, cscan_grid, front_wall, gate, probe_offset_m

from .surface_map import SurfaceFrame


@dataclass(frozen=True)
class UtGateConfig:
    """Gate settings.

    Attributes:
        delay_path_m: Water-equivalent wedge delay line [m] (subtracted from the offset).
        couplant_velocity_m_s: Velocity in the wedge/couplant [m/s].
        search_start_s: Front-wall search start [s] (skips the main bang).
        guard_s: Gap kept after the front wall and before the back wall [s].
        max_depth_s: Longest interval after the front wall searched for the back wall [s].
    """

    delay_path_m: float = 0.010
    couplant_velocity_m_s: float = 1480.0
    search_start_s: float = 2e-6
    guard_s: float = 0.4e-6
    max_depth_s: float = 12e-6


class UtValues(NamedTuple):
    """Per A-scan gate values (all (M,)).

    Attributes:
        offset_m: Probe–surface (couplant) offset [m].
        front_wall_s: Front-wall time from firing [s].
        backwall_s: Back-wall time after the front wall [s].
        backwall_amplitude: Back-wall envelope peak.
        gate_amplitude: Peak in the defect gate.
        first_echo_s: Time of the first echo after the front wall [s]; NaN if none.
    """

    offset_m: F64
    front_wall_s: F64
    backwall_s: F64
    backwall_amplitude: F64
    gate_amplitude: F64
    first_echo_s: F64


def ut_values(
    samples: ArrayLike, sample_rate_hz: float, cfg: UtGateConfig | None = None
) -> UtValues:
    """Gate a batch of A-scans (M, S) sampled at ``sample_rate_hz``."""
    c = cfg or UtGateConfig()
    x = np.asarray(samples, dtype=np.float64)
    fs = float(sample_rate_hz)
    fw = front_wall(x, sample_rate_hz=fs, search_start_s=c.search_start_s)
    t_fw = fw.time_of_flight_s
    offset = probe_offset_m(
        t_fw, couplant_velocity_m_s=c.couplant_velocity_m_s, delay_path_m=c.delay_path_m
    )
    # Stop the back-wall search before the first wedge reverberation at 2·t_fw.
    t_fw_med = float(np.nanmedian(t_fw)) if np.any(np.isfinite(t_fw)) else 0.0
    end = min(c.max_depth_s, 0.9 * t_fw_med) if t_fw_med > 0 else c.max_depth_s
    bw = gate(x, c.guard_s, end, sample_rate_hz=fs, trigger_s=t_fw, mode="peak")
    bw_med = (
        float(np.nanmedian(bw.time_of_flight_s))
        if np.any(np.isfinite(bw.time_of_flight_s))
        else end
    )
    d_end = max(bw_med - c.guard_s, 2.0 * c.guard_s)
    dg = gate(x, c.guard_s, d_end, sample_rate_hz=fs, trigger_s=t_fw, mode="peak")
    amp_med = float(np.nanmedian(bw.amplitude)) if np.any(np.isfinite(bw.amplitude)) else 0.0
    first = gate(
        x,
        c.guard_s,
        bw_med + c.guard_s,
        sample_rate_hz=fs,
        trigger_s=t_fw,
        mode="first",
        threshold=max(0.5 * amp_med, 1e-6),
    )
    return UtValues(
        offset_m=np.asarray(offset, dtype=np.float64),
        front_wall_s=np.asarray(t_fw, dtype=np.float64),
        backwall_s=bw.time_of_flight_s,
        backwall_amplitude=bw.amplitude,
        gate_amplitude=dg.amplitude,
        first_echo_s=first.time_of_flight_s,
    )


@dataclass(frozen=True)
class CScanLayer:
    """One C-scan image and what it holds.

    Attributes:
        kind: ``amplitude`` (defect gate), ``backwall`` (back-wall amplitude), ``tof``
            (first echo after the front wall [s]), ``offset`` (probe offset [m]) or
            ``friction``.
        unit: Unit of the values.
        grid: The image.
    """

    kind: str
    unit: str
    grid: CScanGrid


def grid_geometry(
    points_2d: ArrayLike, cell_m: float, margin_m: float = 0.0
) -> tuple[F64, tuple[int, int]]:
    """A common origin (2,) and shape (H, W) covering all points (N, 2) with a margin."""
    p = np.asarray(points_2d, dtype=np.float64).reshape(-1, 2)
    lo = p.min(axis=0) - margin_m
    hi = p.max(axis=0) + margin_m
    w, h = (np.floor((hi - lo) / cell_m) + 1).astype(int)
    return lo, (int(h), int(w))


def ut_cscans(
    values: UtValues,
    positions_base: ArrayLike,
    frame: SurfaceFrame,
    *,
    cell_m: float = 0.002,
    origin_m: ArrayLike,
    shape: tuple[int, int],
) -> list[CScanLayer]:
    """Bin the gate values at the probe positions (M, 3) into C-scan layers."""
    p2 = frame.to_2d(positions_base)

    def grid(v: ArrayLike) -> CScanGrid:
        return cscan_grid(p2, v, cell_m, origin_m=origin_m, shape=shape)

    return [
        CScanLayer("amplitude", "a.u.", grid(values.gate_amplitude)),
        CScanLayer("backwall", "a.u.", grid(values.backwall_amplitude)),
        CScanLayer("tof", "s", grid(values.first_echo_s)),
        CScanLayer("offset", "m", grid(values.offset_m)),
    ]
