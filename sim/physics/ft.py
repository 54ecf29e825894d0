"""The simulated flange force/torque sensor (implements ``backend.hardware.ForceTorqueSensor``).

It reads the contact wrench the part exerts on the tool (as a gravity-compensated sensor
would), expressed about the tcp in the tcp frame, plus white noise from a seeded generator
and, optionally (the honest plant, :mod:`sim.plant`), a constant per-run bias and a slow
random-walk drift drawn from a second seeded generator (the white-noise stream is the same
with or without them).
Convention: pressing the probe along +tool z into the part reads **Fz < 0** (the part pushes
back along -z); a 50 N press reads Fz ≈ -50 N.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from .physics_cell import PhysicsCell


#: Readings' worth of noise drawn at a time.
_BLOCK = 512


class SimForceTorqueSensor:
    """Noisy contact wrench of a :class:`PhysicsCell`.

    Args:
        cell: The cell whose probe contact is measured.
        seed: Seed of the noise generator (runs are bit-identical for a seed).
        sigma_force_n: Force noise 1σ [N].
        sigma_torque_nm: Torque noise 1σ [N·m].
        bias: 1σ (force [N], torque [N·m]) of the per-run bias, drawn once per axis.
        drift: Random-walk intensity (force [N/√s], torque [N·m/√s]) of the drift.
        period_s: Time between readings [s] (the drift's step).
        drift_seed: Seed of the bias and drift generator.
    """

    def __init__(
        self,
        cell: PhysicsCell,
        *,
        seed: int = 0,
        sigma_force_n: float = 0.05,
        sigma_torque_nm: float = 0.002,
        bias: tuple[float, float] = (0.0, 0.0),
        drift: tuple[float, float] = (0.0, 0.0),
        period_s: float = 0.002,
        drift_seed: int = 1,
    ) -> None:
        self.cell = cell
        self.rng = np.random.default_rng(seed)
        self.sigma = np.array([sigma_force_n] * 3 + [sigma_torque_nm] * 3)
        self._noise: list[list[float]] = []
        self._next = 0
        self._slow = bias != (0.0, 0.0) or drift != (0.0, 0.0)
        self._drift_rng = np.random.default_rng(drift_seed)
        sb = np.array([bias[0]] * 3 + [bias[1]] * 3)
        self.bias: NDArray[np.float64] = self._drift_rng.standard_normal(6) * sb
        """The per-run bias (6,) [N, N·m]."""
        self._drift_step = np.array([drift[0]] * 3 + [drift[1]] * 3) * np.sqrt(period_s)
        self.drift: NDArray[np.float64] = np.zeros(6)
        """The drift (6,) [N, N·m] accumulated so far."""
        self._steps: NDArray[np.float64] = np.zeros((0, 6))
        self._next_step = 0

    def read_wrench(self, T_base_tcp: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """Wrench (6,) (Fx, Fy, Fz, Tx, Ty, Tz) in the tcp frame [N, N·m].

        Args:
            T_base_tcp: Current tcp pose (4, 4) if the caller has it already.
        """
        T = self.cell.T_base_tcp() if T_base_tcp is None else T_base_tcp
        w = self.cell.contacts.wrench_list(T.tolist())
        if self._next == len(self._noise):
            # Drawn in blocks: the same stream as six draws per reading, far cheaper.
            self._noise = (self.rng.standard_normal((_BLOCK, 6)) * self.sigma).tolist()
            self._next = 0
        e = self._noise[self._next]
        self._next += 1
        if self._slow:
            if self._next_step == len(self._steps):
                self._steps = self._drift_rng.standard_normal((_BLOCK, 6)) * self._drift_step
                self._next_step = 0
            self.drift = self.drift + self._steps[self._next_step]
            self._next_step += 1
            out: NDArray[np.float64] = np.array(w) + np.array(e) + self.bias + self.drift
            return out
        return np.array([a + b for a, b in zip(w, e, strict=True)])
