"""A spherical bowl: the concave inside of a cap, bottom at the origin."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, model_validator

from backend.core.arrays import F64

from ..structure import GFRP
from .heightfield import HeightFieldPart
from .part import Decorations


class BowlParams(BaseModel):
    """Scene parameters of ``kind: bowl`` (metres)."""

    model_config = ConfigDict(extra="forbid")
    rim_radius: float = Field(0.25, gt=0, description="Radius of the rim in plan [m].")
    curvature_radius: float = Field(0.35, gt=0, description="Radius of the inner sphere [m].")
    thickness: float = Field(0.005, gt=0)
    mesh_step: float = Field(0.008, gt=0)

    @model_validator(mode="after")
    def _rim_inside_sphere(self) -> BowlParams:
        if self.rim_radius >= self.curvature_radius:
            raise ValueError("rim_radius must be < curvature_radius")
        return self


class Bowl(HeightFieldPart):
    """``z = R − √(R² − ρ²)`` for ``ρ ≤ rim_radius``; the inside faces +z."""

    kind: ClassVar[str] = "bowl"
    Params: ClassVar[type[BaseModel]] = BowlParams

    def __init__(self, params: BowlParams, decorations: Decorations) -> None:
        self.p = params
        self.thickness_m = params.thickness
        super().__init__(GFRP, decorations, params.mesh_step)

    def height(self, x: F64, y: F64) -> F64:
        R = self.p.curvature_radius
        return R - np.sqrt(np.maximum(R**2 - x**2 - y**2, 0.0))

    def domain(self) -> tuple[tuple[float, float], tuple[float, float]]:
        r = self.p.rim_radius
        return (-r, r), (-r, r)

    def in_domain(self, uv: F64) -> NDArray[np.bool_]:
        return np.hypot(uv[:, 0], uv[:, 1]) <= self.p.rim_radius + 1e-9

    def domain_boundary(self, step: float) -> F64:
        r = self.p.rim_radius
        k = max(32, int(np.ceil(2 * np.pi * r / step)))
        a = np.linspace(0.0, 2 * np.pi, k, endpoint=False)
        return r * np.column_stack([np.cos(a), np.sin(a)])
