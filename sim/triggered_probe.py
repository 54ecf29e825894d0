"""The cell's CW probe with buffered, position-triggered acquisition.

:class:`TriggeredUtProbe` wraps the A-scan model :class:`sim.ndt.SimUltrasonicProbe` on
the live tcp pose: each shot's couplant film comes from the *actual* probe pose, contact
force and true surface (:class:`sim.couplant.CouplantFilm`). It implements
``backend.hardware.UltrasonicProbe`` (``fire``) and the ``trigger``/``collect``
acquisition of ``backend.control.TriggeredProbe``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from backend.core.arrays import F64
from backend.hardware import AScan

from .couplant import CouplantFilm
from .ndt import SimUltrasonicProbe, UtProbeConfig
from .scan_truth import ContactTruth
from .structure import LocalStructure


class TriggeredUtProbe:
    """The simulated CW probe with buffered, position-triggered acquisition.

    ``trigger()`` latches what the shot sees *now* (tcp pose, film from the live contact);
    ``collect()`` synthesises every latched shot in batches (like a digitiser's
    acquisition buffer read after the line). ``fire()`` is the single synchronous shot of
    ``backend.hardware.UltrasonicProbe``.

    Args:
        pose: Returns the live T_base_tcp (4, 4).
        structure: Maps base-frame points (K, 3) to the
            :class:`sim.structure.LocalStructure` under them.
        film: Couplant film under the beam (:class:`sim.couplant.CouplantFilm`).
        contact: Returns the live :class:`sim.scan_truth.ContactTruth` (force, contact).
        rng: Noise source of the A-scans.
        config: Probe settings.
        batch: Shots synthesised per batch.
    """

    def __init__(
        self,
        pose: Callable[[], F64],
        structure: Callable[[F64], LocalStructure],
        film: CouplantFilm,
        contact: Callable[[], ContactTruth],
        *,
        rng: np.random.Generator,
        config: UtProbeConfig | None = None,
        batch: int = 256,
    ) -> None:
        self._pose = pose
        self._structure = structure
        self._filmc = film
        self._contact = contact
        self._pending_film: F64 = np.zeros(0)
        self.sim = SimUltrasonicProbe(pose, self._query, rng=rng, config=config)
        self.config = self.sim.config
        self.batch = int(batch)
        self._poses: list[F64] = []
        self._films: list[F64] = []

    def _query(self, points_base: F64) -> tuple[LocalStructure, F64]:
        return self._structure(points_base), self._pending_film

    def _latch(self) -> tuple[F64, F64]:
        T = np.array(self._pose(), dtype=np.float64)
        c = self._contact()
        pts = self.sim.beam_points_base(T)
        return T, self._filmc.film_m(T, pts, c.normal_force_n, c.in_contact)

    def _synthesise(self, poses: F64, films: F64) -> F64:
        self._pending_film = films.reshape(-1)
        try:
            return self.sim.fire_at(poses)
        finally:
            self._pending_film = np.zeros(0)

    def _ascans(self, poses: F64, samples: F64) -> list[AScan]:
        c = self.config
        return [
            AScan(s, c.sample_rate_hz, c.frequency_hz, T)
            for s, T in zip(samples, poses, strict=True)
        ]

    def fire(self) -> AScan:
        """Fire once at the current pose (synchronous)."""
        T, film = self._latch()
        return self._ascans(T[None], self._synthesise(T[None], film))[0]

    def trigger(self) -> None:
        """Latch a shot at the current pose and contact."""
        T, film = self._latch()
        self._poses.append(T)
        self._films.append(film)

    @property
    def pending(self) -> int:
        """Latched shots not yet collected."""
        return len(self._poses)

    def collect(self) -> list[AScan]:
        """A-scans of every latched shot, in trigger order; clears the buffer."""
        out: list[AScan] = []
        poses, films = self._poses, self._films
        self._poses, self._films = [], []
        for i in range(0, len(poses), self.batch):
            P = np.asarray(poses[i : i + self.batch])
            F = np.asarray(films[i : i + self.batch])
            out.extend(self._ascans(P, self._synthesise(P, F)))
        return out

    def film_at(self, T_base_tcp: F64, force_n: float = 50.0) -> F64:
        """Film (K,) [m] under the beam for a pose in contact (ground truth, for tests)."""
        T = np.asarray(T_base_tcp, dtype=np.float64)
        return self._filmc.film_m(T, self.sim.beam_points_base(T), force_n, True)


__all__ = ["TriggeredUtProbe"]
