"""A sphere (radius 150 mm by default) standing on a pedestal; part origin at its centre."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import trimesh
from pydantic import BaseModel, ConfigDict, Field

from backend.core.arrays import F64

from ..errors import SimError
from ..structure import GFRP
from .part import Decorations, Part


class SphereParams(BaseModel):
    """Scene parameters of ``kind: sphere`` (metres, radians)."""

    model_config = ConfigDict(extra="forbid")
    radius: float = Field(0.15, gt=0)
    max_colatitude: float = Field(
        2.6, gt=0, le=np.pi, description="Surface kept from the top pole down to this angle [rad]."
    )
    thickness: float = Field(0.004, gt=0)
    pedestal_radius: float = Field(0.04, gt=0)
    pedestal_height: float = Field(0.6, gt=0)
    subdivisions: int = Field(5, ge=1, le=7)


class Sphere(Part):
    """``S(θ, φ) = r (sin θ cos φ, sin θ sin φ, cos θ)`` (u = colatitude, v = longitude)."""

    kind: ClassVar[str] = "sphere"
    Params: ClassVar[type[BaseModel]] = SphereParams

    def __init__(self, params: SphereParams, decorations: Decorations) -> None:
        if decorations.holes:
            raise SimError("the sphere does not support holes", field="holes")
        self.p = params
        self.thickness_m = params.thickness
        super().__init__(GFRP, decorations, 0.0)

    def surface(self, uv: F64) -> F64:
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        t, f = uv[:, 0], uv[:, 1]
        r = self.p.radius
        return r * np.column_stack([np.sin(t) * np.cos(f), np.sin(t) * np.sin(f), np.cos(t)])

    def uv_of(self, points_part: F64) -> F64:
        p = np.asarray(points_part, dtype=np.float64).reshape(-1, 3)
        rho = np.linalg.norm(p, axis=1)
        return np.column_stack(
            [np.arccos(np.clip(p[:, 2] / rho, -1, 1)), np.arctan2(p[:, 1], p[:, 0])]
        )

    def domain(self) -> tuple[tuple[float, float], tuple[float, float]]:
        return (0.0, self.p.max_colatitude), (-np.pi, np.pi)

    def normals(self, uv: F64, h: float = 1e-6) -> F64:
        s = self.surface(uv)
        return np.asarray(s / np.linalg.norm(s, axis=1, keepdims=True))

    def _build_mesh(self) -> tuple[trimesh.Trimesh, F64]:
        ico = trimesh.creation.icosphere(subdivisions=self.p.subdivisions, radius=self.p.radius)
        centroid_uv = self.uv_of(ico.triangles_center)
        keep = centroid_uv[:, 0] <= self.p.max_colatitude
        mesh = trimesh.Trimesh(ico.vertices, ico.faces[keep], process=False)
        mesh.remove_unreferenced_vertices()
        return mesh, self.uv_of(mesh.vertices)

    def chordal_error(self) -> float:
        mesh = self.mesh
        tri = mesh.triangles
        samples = np.concatenate(
            [tri.mean(axis=1), 0.5 * (tri + np.roll(tri, 1, axis=1)).reshape(-1, 3)]
        )
        return float(np.max(self.p.radius - np.linalg.norm(samples, axis=1)))

    @property
    def support_meshes(self) -> list[trimesh.Trimesh]:
        p = self.p
        ped = trimesh.creation.cylinder(radius=p.pedestal_radius, height=p.pedestal_height)
        # The pedestal's top sits just inside the sphere so the two touch.
        top = -np.sqrt(p.radius**2 - p.pedestal_radius**2) + 0.002
        ped.apply_translation([0.0, 0.0, top - 0.5 * p.pedestal_height])
        return [ped]
