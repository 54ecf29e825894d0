"""The simulated conformable-wedge UT probe behind :class:`backend.hardware.UltrasonicProbe`.

The probe knows only two callables, so it does not depend on the robot or the parts
library: one returns the current ``T_base_tcp``, the other answers what lies under
points of the base frame (a :class:`LocalStructure` and the couplant film thickness
there). The physics engineer wires them to the MuJoCo robot and ``Part.structure_at``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from backend.hardware import AScan
from sim.structure import LocalStructure

from .errors import NdtSimError
from .ultrasound import WATER_WEDGE, Couplant, beam_sample_points, synthesize_ascans

PoseFn = Callable[[], NDArray[np.float64]]
"""Returns the probe pose T_base_tcp (4, 4)."""

StructureQuery = Callable[[NDArray[np.float64]], tuple[LocalStructure, NDArray[np.float64]]]
"""Maps points (K, 3) in the base frame to (structure under them, couplant film (K,) [m])."""


@dataclass(frozen=True)
class UtProbeConfig:
    """Settings of the simulated CW probe and its digitiser.

    Attributes:
        frequency_hz: Centre frequency [Hz].
        bandwidth: −6 dB fractional bandwidth.
        sample_rate_hz: Digitiser rate [Hz].
        duration_s: Record length [s].
        delay_path_m: Water-equivalent wedge delay line [m] added to the couplant film.
        beam_radius_m: Beam radius at the surface [m] (the footprint the echo averages).
        beam_rings: Rings of rays across the beam (0 = a single ray).
        noise_rms: Electronic noise (main bang = 1).
        couplant: Wedge/couplant properties.
    """

    frequency_hz: float = 5e6
    bandwidth: float = 0.6
    sample_rate_hz: float = 100e6
    duration_s: float = 40e-6
    delay_path_m: float = 0.010
    beam_radius_m: float = 3e-3
    beam_rings: int = 2
    noise_rms: float = 1e-4
    couplant: Couplant = field(default_factory=lambda: WATER_WEDGE)


class SimUltrasonicProbe:
    """A-scans at the current probe pose (implements ``UltrasonicProbe``).

    Args:
        pose: Callable giving the current T_base_tcp (4, 4).
        query: Callable giving the structure and couplant film under base-frame points.
        rng: Noise source.
        config: Probe settings.
    """

    def __init__(
        self,
        pose: PoseFn,
        query: StructureQuery,
        *,
        rng: np.random.Generator,
        config: UtProbeConfig | None = None,
    ) -> None:
        self._pose = pose
        self._query = query
        self._rng = rng
        self.config = config or UtProbeConfig()
        if self.config.beam_rings > 0:
            self._offsets, self._weights = beam_sample_points(
                self.config.beam_radius_m, rings=self.config.beam_rings
            )
        else:
            self._offsets, self._weights = np.zeros((1, 2)), np.ones(1)

    def beam_points_base(self, T_base_tcp: NDArray[np.float64]) -> NDArray[np.float64]:
        """Ray footprint points (N·K, 3) in the base frame for poses (N, 4, 4) or (4, 4)."""
        T = np.asarray(T_base_tcp, dtype=np.float64).reshape(-1, 4, 4)
        p_tcp = np.concatenate([self._offsets, np.zeros((self._offsets.shape[0], 1))], axis=1)
        pts: NDArray[np.float64] = np.einsum("nij,kj->nki", T[:, :3, :3], p_tcp) + T[:, None, :3, 3]
        return pts.reshape(-1, 3)

    def fire_at(self, T_base_tcp: NDArray[np.float64]) -> NDArray[np.float64]:
        """A-scans (N, S) at N poses (N, 4, 4) without moving (for grids and tests)."""
        pts = self.beam_points_base(T_base_tcp)
        structure, film = self._query(pts)
        film = np.asarray(film, dtype=np.float64).reshape(-1)
        if len(structure) != pts.shape[0] or film.shape[0] != pts.shape[0]:
            raise NdtSimError(
                f"query answered {len(structure)} structure points and {film.shape[0]} films "
                f"for {pts.shape[0]} points",
                field="query",
            )
        c = self.config
        return synthesize_ascans(
            structure,
            c.delay_path_m + film,
            frequency_hz=c.frequency_hz,
            sample_rate_hz=c.sample_rate_hz,
            duration_s=c.duration_s,
            rng=self._rng,
            bandwidth=c.bandwidth,
            couplant=c.couplant,
            noise_rms=c.noise_rms,
            beam_weights=self._weights,
        )

    def fire(self) -> AScan:
        """Fire once at the current pose."""
        T = np.asarray(self._pose(), dtype=np.float64)
        samples = self.fire_at(T[None])[0]
        return AScan(
            samples=samples,
            sample_rate_hz=self.config.sample_rate_hz,
            frequency_hz=self.config.frequency_hz,
            T_base_tcp=T.copy(),
        )
