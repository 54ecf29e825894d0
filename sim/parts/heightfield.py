"""Parts whose outer surface is a height field ``z = h(x, y)`` over a region of the xy plane."""

from __future__ import annotations

import abc

import numpy as np

from .part import F64, Part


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
