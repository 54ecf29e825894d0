"""Laminate materials the UT data stage converts times of flight with.

A table in code, keyed by the part's material name, until parts carry their material in the
database (a ``material`` column on ``parts``, proposed in the issue's report). Velocities are
longitudinal, through the thickness, as the simulated cell's laminates have them (the
simulator's ``sim.structure`` values; a real part's would come from a calibration block).
"""

from __future__ import annotations

from dataclasses import dataclass

from .errors import NdtError


@dataclass(frozen=True)
class UtMaterial:
    """Acoustic properties of a laminate.

    Attributes:
        name: Material name (the key of :data:`MATERIALS`).
        velocity_m_s: Longitudinal velocity through the thickness [m/s].
        density_kg_m3: Density [kg/m³] (acoustic impedance ρ·v).
    """

    name: str
    velocity_m_s: float
    density_kg_m3: float


MATERIALS: dict[str, UtMaterial] = {
    "CFRP": UtMaterial("CFRP", 2950.0, 1550.0),
    "GFRP": UtMaterial("GFRP", 2700.0, 1900.0),
}
"""Known materials by name (upper case): carbon- and glass-fibre reinforced plastic."""


def material(name: str) -> UtMaterial:
    """The material called ``name`` (case-insensitive).

    Raises:
        NdtError: An unknown name; the message lists the known ones.
    """
    m = MATERIALS.get(str(name).strip().upper())
    if m is None:
        known = ", ".join(sorted(MATERIALS))
        raise NdtError(f"unknown material {name!r}; known materials: {known}", field="material")
    return m
