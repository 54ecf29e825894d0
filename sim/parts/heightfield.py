"""Parts whose outer surface is a height field ``z = h(x, y)`` over a region of the xy plane."""

from __future__ import annotations

import abc
from typing import Protocol

import numpy as np

from backend.core.arrays import F64

from .part import Part


class HeightFieldPart(Part):
    """A part with ``S(u, v) = (u, v, h(u, v))``; its outward normal points to +z."""

    @abc.abstractmethod
    def height(self, x: F64, y: F64) -> F64:
        """Surface height (N,) [m] over points (N,) of the xy plane."""

    def surface(self, uv: F64) -> F64:
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        return np.column_stack([uv[:, 0], uv[:, 1], self.height(uv[:, 0], uv[:, 1])])

    def uv_of(self, points_part: F64) -> F64:
        return np.asarray(points_part, dtype=np.float64).reshape(-1, 3)[:, :2].copy()


class _PlateSize(Protocol):
    width: float
    depth: float


class FlatPlate(HeightFieldPart):
    """A flat plate centred on the origin, top face at z = 0.

    Subclasses set ``p`` (their params, with ``width`` along x and ``depth`` along y [m])
    before ``HeightFieldPart.__init__`` builds the mesh.
    """

    p: _PlateSize

    def height(self, x: F64, y: F64) -> F64:
        return np.zeros_like(x)

    def domain(self) -> tuple[tuple[float, float], tuple[float, float]]:
        return (-0.5 * self.p.width, 0.5 * self.p.width), (-0.5 * self.p.depth, 0.5 * self.p.depth)
