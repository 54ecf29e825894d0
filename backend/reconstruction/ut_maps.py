"""UT gates along a scan → calibrated values per A-scan → filled C-scan layers on the map.

The gating itself is ``backend.ndt.read_ascans`` with a :class:`~backend.ndt.GateSet`
(front wall → offset; back-wall, defect and thickness gates; % FSH at a recorded gain;
depths from the material's velocity). Each A-scan's values are painted over the probe's
face (``backend.ndt.footprint_grid``, nearest centre wins) on one grid in the map frame
(``SurfaceFrame``), the grid every view of the scan shares: PNGs, twin layers, indications
and the Open NDE export.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from backend.core.arrays import F64
from backend.ndt import (
    CScanGrid,
    GateSet,
    Resolve,
    UtReadings,
    footprint_grid,
    read_ascans,
)

from .surface_map import SurfaceFrame

UtValues = UtReadings
"""Per A-scan gate values (``backend.ndt.UtReadings``)."""

PROBE_FACE_M = 0.025
"""Edge of the conformable wedge's square face [m] (backend/robot/tools/cw_probe.yaml)."""


@dataclass(frozen=True)
class UtGateConfig:
    """The probe's delay line and the automatic gates' rules.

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
    guard_s: float = 0.6e-6
    max_depth_s: float = 12e-6

    def gate_set(self) -> GateSet:
        """The automatic gate set with these rules."""
        return GateSet(
            search_start_s=self.search_start_s, guard_s=self.guard_s, max_depth_s=self.max_depth_s
        )


def gate_scan(
    samples: ArrayLike,
    sample_rate_hz: float,
    cfg: UtGateConfig | None = None,
    *,
    gates: GateSet | None = None,
    velocity_m_s: float | None = None,
) -> tuple[UtReadings, GateSet]:
    """Gate A-scans (M, S); the readings and the resolved gate set.

    Args:
        samples: (M, S) A-scans.
        sample_rate_hz: Sampling rate [Hz].
        cfg: Delay line and automatic-gate rules.
        gates: Gate set (overrides ``cfg``'s rules); ``None`` gates resolve from the data.
        velocity_m_s: Laminate velocity [m/s]; ``None``: thickness NaN.
    """
    c = cfg or UtGateConfig()
    return read_ascans(
        samples,
        sample_rate_hz,
        gates or c.gate_set(),
        velocity_m_s=velocity_m_s,
        couplant_velocity_m_s=c.couplant_velocity_m_s,
        delay_path_m=c.delay_path_m,
    )


def ut_values(
    samples: ArrayLike, sample_rate_hz: float, cfg: UtGateConfig | None = None
) -> UtValues:
    """Gate a batch of A-scans (M, S) with the automatic gates (no thickness)."""
    return gate_scan(samples, sample_rate_hz, cfg)[0]


@dataclass(frozen=True)
class CScanLayer:
    """One C-scan image and what it holds.

    Attributes:
        kind: ``amplitude`` (defect gate [% FSH]), ``backwall`` (back-wall echo [% FSH]),
            ``tof`` (first echo after the front wall [s]), ``thickness`` (its depth [m]),
            ``offset`` (probe offset [m]), ``friction`` or ``friction_relative`` (1).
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
    x_axes_base: ArrayLike | None = None,
    face_m: float = PROBE_FACE_M,
    resolve: Resolve = "nearest",
) -> list[CScanLayer]:
    """Paint the gate values of the A-scans at probe positions (M, 3) over the probe face.

    Args:
        values: Per A-scan readings.
        positions_base: (M, 3) probe centres (tcp) in the base frame [m].
        frame: The map frame.
        cell_m: Cell edge [m].
        origin_m: (2,) grid origin in the map frame [m].
        shape: (H, W) grid size.
        x_axes_base: (M, 3) probe x axes (base frame) turning the face; default map x.
        face_m: Probe face edge [m].
        resolve: Overlap rule (``nearest`` centre by default).

    Returns:
        Layers ``amplitude``, ``backwall``, ``tof``, ``thickness`` (only with a velocity),
        ``offset``.
    """
    p2 = frame.to_2d(positions_base)
    ax2 = None
    if x_axes_base is not None:
        ax2 = np.asarray(x_axes_base, dtype=np.float64).reshape(-1, 3) @ frame.T_base_map[:3, :2]

    def grid(v: ArrayLike) -> CScanGrid:
        return footprint_grid(
            p2,
            v,
            cell_m,
            face_m=face_m,
            origin_m=origin_m,
            shape=shape,
            x_axes_2d=ax2,
            resolve=resolve,
        )

    out = [
        CScanLayer("amplitude", "%FSH", grid(values.defect_fsh)),
        CScanLayer("backwall", "%FSH", grid(values.backwall_fsh)),
        CScanLayer("tof", "s", grid(values.first_echo_s)),
    ]
    if np.any(np.isfinite(values.thickness_m)):
        out.append(CScanLayer("thickness", "m", grid(values.thickness_m)))
    out.append(CScanLayer("offset", "m", grid(values.offset_m)))
    return out
