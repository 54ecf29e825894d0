"""The simulated flange force/torque sensor (implements ``backend.hardware.ForceTorqueSensor``).

It reads the contact wrench the part exerts on the tool (as a gravity-compensated sensor
would), expressed about the tcp in the tcp frame, plus white noise from a seeded generator.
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
    """

    def __init__(
        self,
        cell: PhysicsCell,
        *,
        seed: int = 0,
        sigma_force_n: float = 0.05,
        sigma_torque_nm: float = 0.002,
    ) -> None:
        self.cell = cell
        self.rng = np.random.default_rng(seed)
        self.sigma = np.array([sigma_force_n] * 3 + [sigma_torque_nm] * 3)
        self._noise: list[list[float]] = []
        self._next = 0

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
        return np.array([a + b for a, b in zip(w, e, strict=True)])
