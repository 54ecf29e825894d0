"""Ground-truth structures for the NDT tests: flat CFRP lines and grids, a hull-like GFRP panel."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from backend.ndt import GateResult, depth_from_tof, front_wall, gate
from sim.ndt import synthesize_ascans
from sim.structure import CFRP, GFRP, DefectKind, LocalStructure

FS_UT = 100e6
"""Digitiser rate of the synthetic A-scan lines [Hz]."""

FIRST_ECHO_THRESHOLD = 1.5e-3
"""First-echo threshold: well above the noise envelope, below the 10 MHz back wall."""


@dataclass(frozen=True)
class RectDefect:
    """An axis-aligned defect footprint [m] at a depth [m]."""

    x0: float
    x1: float
    y0: float
    y1: float
    depth_m: float
    kind: DefectKind

    def contains(self, xy: NDArray[np.float64]) -> NDArray[np.bool_]:
        x, y = xy[..., 0], xy[..., 1]
        return (x >= self.x0) & (x < self.x1) & (y >= self.y0) & (y < self.y1)


def flat_cfrp(
    xy: NDArray[np.float64], defects: list[RectDefect], thickness_m: float = 0.007
) -> LocalStructure:
    """A flat CFRP laminate with rectangular defects, queried at points (N, 2)."""
    n = xy.shape[0]
    depth = np.full(n, np.nan)
    kind = np.zeros(n, dtype=np.int8)
    for d in defects:
        inside = d.contains(xy) & ~(depth < d.depth_m)
        depth[inside] = d.depth_m
        kind[inside] = int(d.kind)
    return LocalStructure(CFRP, np.full(n, thickness_m), depth, kind, np.zeros(n), np.zeros(n))


@dataclass(frozen=True)
class HullPanel:
    """A GFRP hull panel: skin on foam with stiffeners (thesis ch. 6.2, Figs. 6.5–6.8).

    Stiffeners run along y at x = stiffener_x (centres), each stiffener_width_m wide,
    bonded behind the skin (no foam there). The skin is slightly thinner mid-bay.
    """

    stiffener_x: tuple[float, ...] = (0.1, 0.3, 0.5)
    stiffener_width_m: float = 0.04
    skin_m: float = 0.015
    mid_bay_thinning_m: float = 0.0015
    core_m: float = 0.04
    defects: tuple[RectDefect, ...] = (
        RectDefect(0.25, 0.35, 0.05, 0.15, 0.002, DefectKind.back_drilled),
        RectDefect(0.15, 0.25, 0.25, 0.35, 0.005, DefectKind.back_drilled),
    )

    def structure_at(self, xy: NDArray[np.float64]) -> LocalStructure:
        n = xy.shape[0]
        dist = np.min(np.abs(xy[:, 0:1] - np.asarray(self.stiffener_x)[None, :]), axis=1)
        half = self.stiffener_width_m / 2
        stiff = np.clip(half + 0.0025 - dist, 0.0, 0.005) / 0.005
        pitch = float(np.min(np.diff(self.stiffener_x))) if len(self.stiffener_x) > 1 else 0.2
        bay = np.clip((dist - half) / (pitch / 2 - half), 0.0, 1.0)
        thickness = self.skin_m - self.mid_bay_thinning_m * np.sin(np.pi * bay / 2) ** 2
        core = np.where(stiff < 1.0, self.core_m, 0.0)
        depth = np.full(n, np.nan)
        kind = np.zeros(n, dtype=np.int8)
        for d in self.defects:
            inside = d.contains(xy)
            depth[inside] = d.depth_m
            kind[inside] = int(d.kind)
        return LocalStructure(GFRP, thickness, depth, kind, stiff, core)


def line_scans(
    structure: LocalStructure, delay_m: float, frequency_hz: float, rng: np.random.Generator
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A-scans (N, S) of a line of probe positions over ``structure`` with a random couplant
    film (|N(0, 0.36 mm)|, the thesis's offset spread) on top of the delay path; (film, scans)."""
    film = np.abs(rng.normal(0.0, 0.36e-3, len(structure)))
    scans = synthesize_ascans(
        structure,
        delay_m + film,
        frequency_hz=frequency_hz,
        sample_rate_hz=FS_UT,
        duration_s=40e-6,
        rng=rng,
    )
    return film, scans


def first_echo_depth(
    scans: NDArray[np.float64], velocity_m_s: float
) -> tuple[GateResult, NDArray[np.float64]]:
    """Front wall and the depth (N,) [m] of the first echo after it (back wall or defect)."""
    fw = front_wall(scans, sample_rate_hz=FS_UT, search_end_s=20e-6)
    first = gate(
        scans,
        0.6e-6,
        6e-6,
        sample_rate_hz=FS_UT,
        trigger_s=fw.time_of_flight_s,
        mode="first",
        threshold=FIRST_ECHO_THRESHOLD,
    )
    return fw, depth_from_tof(first.time_of_flight_s, velocity_m_s=velocity_m_s)
