"""A flat plate with port holes (the holes come from the scene)."""

from __future__ import annotations

from typing import ClassVar

from pydantic import BaseModel, ConfigDict, Field

from ..structure import GFRP
from .heightfield import FlatPlate
from .part import Decorations


class HoledPlateParams(BaseModel):
    """Scene parameters of ``kind: holed_plate`` (metres); the plate's top face is z = 0."""

    model_config = ConfigDict(extra="forbid")
    width: float = Field(1.0, gt=0, description="Extent along x [m].")
    depth: float = Field(0.7, gt=0, description="Extent along y [m].")
    thickness: float = Field(0.006, gt=0)
    mesh_step: float = Field(0.05, gt=0)


class HoledPlate(FlatPlate):
    """A flat plate centred on the origin, top face at z = 0."""

    kind: ClassVar[str] = "holed_plate"
    Params: ClassVar[type[BaseModel]] = HoledPlateParams
    p: HoledPlateParams

    def __init__(self, params: HoledPlateParams, decorations: Decorations) -> None:
        self.p = params
        self.thickness_m = params.thickness
        super().__init__(GFRP, decorations, params.mesh_step)
