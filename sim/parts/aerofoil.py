"""A mock aerofoil panel: doubly curved, a cosine section bowed along its span."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from backend.core.arrays import F64

from ..structure import CFRP
from .heightfield import HeightFieldPart
from .part import Decorations


class AerofoilParams(BaseModel):
    """Scene parameters of ``kind: aerofoil`` (metres)."""

    model_config = ConfigDict(extra="forbid")
    span: float = Field(1.2, gt=0, description="Extent along x [m].")
    chord: float = Field(0.6, gt=0, description="Extent along y [m].")
    height: float = Field(0.12, gt=0, description="Section height above its edges [m].")
    bow: float = Field(0.04, ge=0, description="Rise of the span's middle over its ends [m].")
    thickness: float = Field(0.004, gt=0)
    mesh_step: float = Field(0.01, gt=0)


class Aerofoil(HeightFieldPart):
    """``z = height·cos(π y / chord) + bow·(1 − (2x/span − 1)²)`` over the planform."""

    kind: ClassVar[str] = "aerofoil"
    Params: ClassVar[type[BaseModel]] = AerofoilParams

    def __init__(self, params: AerofoilParams, decorations: Decorations) -> None:
        self.p = params
        self.thickness_m = params.thickness
        super().__init__(CFRP, decorations, params.mesh_step)

    def height(self, x: F64, y: F64) -> F64:
        p = self.p
        return p.height * np.cos(np.pi * y / p.chord) + p.bow * (1 - (2 * x / p.span - 1) ** 2)

    def domain(self) -> tuple[tuple[float, float], tuple[float, float]]:
        return (0.0, self.p.span), (-0.5 * self.p.chord, 0.5 * self.p.chord)
