"""The flat 7 mm CFRP plate of thesis ch. 5 with five bonded support struts behind it."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import trimesh
from pydantic import BaseModel, ConfigDict, Field

from backend.core.arrays import F64

from ..structure import CFRP
from .heightfield import FlatPlate
from .part import Decorations


class CFRPPlateParams(BaseModel):
    """Scene parameters of ``kind: cfrp_plate`` (metres); top face at z = 0."""

    model_config = ConfigDict(extra="forbid")
    width: float = Field(1.2, gt=0, description="Extent along x [m].")
    depth: float = Field(0.8, gt=0, description="Extent along y [m]; struts run along y.")
    thickness: float = Field(0.007, gt=0)
    n_struts: int = Field(5, ge=0)
    strut_width: float = Field(0.04, gt=0)
    strut_height: float = Field(0.06, gt=0)
    mesh_step: float = Field(0.05, gt=0)


class CFRPPlate(FlatPlate):
    """A flat CFRP plate centred on the origin with struts bonded underneath along y."""

    kind: ClassVar[str] = "cfrp_plate"
    Params: ClassVar[type[BaseModel]] = CFRPPlateParams
    p: CFRPPlateParams

    def __init__(self, params: CFRPPlateParams, decorations: Decorations) -> None:
        self.p = params
        self.thickness_m = params.thickness
        super().__init__(CFRP, decorations, params.mesh_step)

    @property
    def strut_x(self) -> F64:
        """Strut centre lines x (n_struts,) [m], evenly spread with half a pitch at the ends."""
        n = self.p.n_struts
        pitch = self.p.width / max(n, 1)
        return np.asarray(-0.5 * self.p.width + pitch * (np.arange(n) + 0.5), dtype=np.float64)

    def internal(self, points_part: F64) -> tuple[F64, F64]:
        x = points_part[:, 0]
        s = np.zeros(len(x))
        for xc in self.strut_x:
            s = np.maximum(s, (np.abs(x - xc) <= 0.5 * self.p.strut_width).astype(np.float64))
        return s, np.zeros(len(x))

    @property
    def support_meshes(self) -> list[trimesh.Trimesh]:
        p = self.p
        out = []
        for xc in self.strut_x:
            box = trimesh.creation.box(extents=[p.strut_width, p.depth, p.strut_height])
            box.apply_translation([xc, 0.0, -p.thickness - 0.5 * p.strut_height])
            out.append(box)
        return out
