"""A stretch of a Wigley-form hull: the standard parametric ship hull.

Half-breadth ``y = B/2 · (1 − (2x/L)²) · (1 − (z/T)²)`` for ``|x| ≤ L/2``,
``−T ≤ z ≤ 0``: x along the hull toward the bow, z up with the waterline (the
widest section, here the top of the modelled side) at 0, y to starboard. The part
is the starboard side between ``x_start`` and ``x_end``; toward the bow the
waterlines close in, so the side turns further from the ship's axis and its
sections grow more curved relative to their breadth. The laminate is a GFRP skin
over a foam core held by stiffener bonds 40 mm wide: transverse frames every
``frame_spacing`` along x and longitudinal stringers every ``stringer_spacing``
down from the waterline.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from backend.core.arrays import F64

from ..structure import GFRP
from .part import Decorations, Part


class WigleyHullParams(BaseModel):
    """Scene parameters of ``kind: wigley_hull`` (metres)."""

    model_config = ConfigDict(extra="forbid")
    length: float = Field(17.0, gt=0, description="Hull length L [m].")
    beam: float = Field(5.5, gt=0, description="Beam B [m].")
    draft: float = Field(2.0, gt=0, description="Draft T [m]; the side spans −T ≤ z ≤ 0.")
    x_start: float = Field(3.5, description="Aft end of the section [m] (x = 0 is midships).")
    x_end: float = Field(6.5, description="Forward end of the section [m].")
    skin_thickness: float = Field(0.012, gt=0)
    core_thickness: float = Field(0.030, ge=0)
    stiffener_width: float = Field(0.040, gt=0)
    stiffener_depth: float = Field(0.025, ge=0, description="Extra laminate at a bond [m].")
    frame_spacing: float = Field(0.5, gt=0)
    stringer_spacing: float = Field(0.5, gt=0)
    mesh_step: float = Field(0.025, gt=0)


class WigleyHull(Part):
    """Starboard side of a Wigley hull between ``x_start`` and ``x_end`` (u = z, v = x)."""

    kind: ClassVar[str] = "wigley_hull"
    Params: ClassVar[type[BaseModel]] = WigleyHullParams

    def __init__(self, params: WigleyHullParams, decorations: Decorations) -> None:
        self.p = params
        self.thickness_m = params.skin_thickness
        super().__init__(GFRP, decorations, params.mesh_step)

    def half_breadth(self, x: F64, z: F64) -> F64:
        """``y(x, z)`` [m]."""
        p = self.p
        return 0.5 * p.beam * (1.0 - (2.0 * x / p.length) ** 2) * (1.0 - (z / p.draft) ** 2)

    def surface(self, uv: F64) -> F64:
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        z, x = uv[:, 0], uv[:, 1]
        return np.column_stack([x, self.half_breadth(x, z), z])

    def uv_of(self, points_part: F64) -> F64:
        p = np.asarray(points_part, dtype=np.float64).reshape(-1, 3)
        return np.column_stack([p[:, 2], p[:, 0]])

    def domain(self) -> tuple[tuple[float, float], tuple[float, float]]:
        return (-self.p.draft, 0.0), (self.p.x_start, self.p.x_end)

    def _bond_fraction(self, d: F64) -> F64:
        # Trapezoidal bond: full over the middle half, tapering to nothing at ±width/2.
        w = self.p.stiffener_width
        return np.clip((0.5 * w - np.abs(d)) / (0.25 * w), 0.0, 1.0)

    def internal(self, points_part: F64) -> tuple[F64, F64]:
        p = self.p
        x, z = points_part[:, 0], points_part[:, 2]
        dx = x - p.x_start
        dx = dx - p.frame_spacing * np.round(dx / p.frame_spacing)
        dz = z - p.stringer_spacing * np.round(z / p.stringer_spacing)
        # Arc length across a frame is |S_x|·Δx; the side's slope along x is modest.
        y_x = -0.5 * p.beam * 8.0 * x / p.length**2 * (1.0 - (z / p.draft) ** 2)
        y_z = -0.5 * p.beam * (1.0 - (2.0 * x / p.length) ** 2) * 2.0 * z / p.draft**2
        s = np.maximum(
            self._bond_fraction(dx * np.sqrt(1 + y_x**2)),
            self._bond_fraction(dz * np.sqrt(1 + y_z**2)),
        )
        return s, p.core_thickness * (1.0 - s)

    def base_thickness(self, points_part: F64) -> F64:
        s, _ = self.internal(points_part)
        return self.p.skin_thickness + s * self.p.stiffener_depth
