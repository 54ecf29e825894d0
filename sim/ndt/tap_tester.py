"""The simulated instrumented tap tester on a live tool pose (implements ``TapTester``).

Each tap strikes a footprint of points around the tcp and samples rings around it for
the modal-conversion contrast, asks the structure under them and synthesises force and
sound with the tap model of :mod:`sim.ndt.tap`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from backend.hardware import TapRecord
from sim.structure import LocalStructure

from .errors import NdtSimError
from .tap import TapperParams, TapSignals, synthesize_taps

PoseFn = Callable[[], NDArray[np.float64]]
TapQuery = Callable[[NDArray[np.float64]], LocalStructure]
"""Maps points (K, 3) in the base frame to the structure under them."""


class SimTapTester:
    """Taps at the current tool pose (implements ``TapTester``).

    Args:
        pose: Callable giving the current T_base_tcp (4, 4).
        query: Callable giving the structure under base-frame points.
        rng: Noise source.
        params: Tapper parameters.
        sample_rate_hz: Sampling rate [Hz].
        duration_s: Record length [s].
        footprint_radius_m: Radius of the struck region sampled around the tcp [m]
            (0 = the tcp point only).
        semilocal_radii_m: Radii [m] of the rings (8 points each) that sample the
            semi-locality for the modal-conversion contrast; empty = none.
    """

    def __init__(
        self,
        pose: PoseFn,
        query: TapQuery,
        *,
        rng: np.random.Generator,
        params: TapperParams | None = None,
        sample_rate_hz: float = 500e3,
        duration_s: float = 4e-3,
        footprint_radius_m: float = 0.005,
        semilocal_radii_m: tuple[float, ...] = (0.02, 0.04),
    ) -> None:
        self._pose = pose
        self._query = query
        self._rng = rng
        self.params = params or TapperParams()
        self.sample_rate_hz = sample_rate_hz
        self.duration_s = duration_s
        if footprint_radius_m > 0.0:
            self._offsets = np.concatenate([np.zeros((1, 2)), _ring(footprint_radius_m, 6)])
            self._weights = np.array([2.0, 1, 1, 1, 1, 1, 1]) / 8.0
        else:
            self._offsets, self._weights = np.zeros((1, 2)), np.ones(1)
        rings = [_ring(r, 8) for r in semilocal_radii_m]
        self._ring_offsets = np.concatenate(rings) if rings else np.zeros((0, 2))

    @staticmethod
    def _points_base(T: NDArray[np.float64], offsets: NDArray[np.float64]) -> NDArray[np.float64]:
        p_tcp = np.concatenate([offsets, np.zeros((offsets.shape[0], 1))], axis=1)
        pts: NDArray[np.float64] = np.einsum("nij,kj->nki", T[:, :3, :3], p_tcp) + T[:, None, :3, 3]
        return pts.reshape(-1, 3)

    def _ask(self, pts: NDArray[np.float64]) -> LocalStructure:
        structure = self._query(pts)
        if len(structure) != pts.shape[0]:
            raise NdtSimError(
                f"query answered {len(structure)} points for {pts.shape[0]}", field="query"
            )
        return structure

    def tap_at(self, T_base_tcp: NDArray[np.float64]) -> TapSignals:
        """Taps at N poses (N, 4, 4) without moving (for grids and tests)."""
        T = np.asarray(T_base_tcp, dtype=np.float64).reshape(-1, 4, 4)
        structure = self._ask(self._points_base(T, self._offsets))
        semilocal = None
        if self._ring_offsets.shape[0]:
            semilocal = self._ask(self._points_base(T, self._ring_offsets))
        return synthesize_taps(
            structure,
            params=self.params,
            sample_rate_hz=self.sample_rate_hz,
            duration_s=self.duration_s,
            rng=self._rng,
            positions_m=T[:, :3, 3],
            footprint_weights=self._weights,
            semilocal=semilocal,
        )

    def tap(self) -> TapRecord:
        """Tap once at the current pose."""
        T = np.asarray(self._pose(), dtype=np.float64)
        sig = self.tap_at(T[None])
        return TapRecord(
            t_s=sig.t_s, force_n=sig.force_n[0], sound=sig.sound[0], T_base_tcp=T.copy()
        )


def _ring(radius_m: float, count: int) -> NDArray[np.float64]:
    ang = 2.0 * np.pi * np.arange(count) / count
    return radius_m * np.stack([np.cos(ang), np.sin(ang)], axis=1)


__all__ = ["PoseFn", "SimTapTester", "TapQuery"]
