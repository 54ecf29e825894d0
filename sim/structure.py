"""What lies under a surface point: the values the UT and tap-test models read.

The parts library answers ``Part.structure_at(points_part)`` with a
:class:`LocalStructure`; the NDT sensor models turn it into A-scans and taps.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


class DefectKind(enum.IntEnum):
    none = 0
    delamination = 1
    disbond = 2
    back_drilled = 3


@dataclass(frozen=True)
class Material:
    """Bulk properties of a laminate.

    Attributes:
        name: Human-readable name (``"CFRP"``, ``"GFRP"``).
        velocity_m_s: Longitudinal sound velocity [m/s].
        density_kg_m3: Density [kg/m³].
        youngs_modulus_pa: Through-thickness-relevant Young's modulus [Pa].
        attenuation_db_per_m_mhz: Ultrasonic attenuation [dB/(m·MHz)].
    """

    name: str
    velocity_m_s: float
    density_kg_m3: float
    youngs_modulus_pa: float
    attenuation_db_per_m_mhz: float


CFRP = Material("CFRP", 2950.0, 1550.0, 10e9, 400.0)
GFRP = Material("GFRP", 2700.0, 1900.0, 12e9, 600.0)


@dataclass(frozen=True)
class LocalStructure:
    """Structure under N surface points (all arrays have shape (N,)).

    Attributes:
        material: Laminate material (one per part).
        thickness_m: Laminate thickness under each point [m] (the back wall depth).
        defect_depth_m: Depth of the shallowest defect below the outer surface [m]; NaN = none.
        defect_kind: :class:`DefectKind` code per point.
        stiffener: Fraction in [0, 1] of an internal stiffener directly behind the point.
        core_thickness_m: Foam core thickness behind the skin [m]; 0 where there is none.
    """

    material: Material
    thickness_m: NDArray[np.float64]
    defect_depth_m: NDArray[np.float64]
    defect_kind: NDArray[np.int8]
    stiffener: NDArray[np.float64]
    core_thickness_m: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.thickness_m.shape[0])
