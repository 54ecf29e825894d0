"""Indications: connected regions of a C-scan past a threshold, sized on the map.

A map calls an indication where its cells pass a threshold (``thickness``: a first echo
shallower than ``1 − thinning`` times the map's nominal, its median, thickness;
``amplitude``: a defect-gate echo at or above the gate's threshold in % FSH); cells
connected by an edge form one region, and regions smaller than ``min_area_m2`` are
dropped (noise, a single stray A-scan). Regions are measured in the map plane: the centre
is the centroid of the cells, ``size_m`` their extent along the principal axes (the
edges of a rectangle, the diameter of a disc, up to one cell), ``area_m2`` the cell area.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy import ndimage

from backend.core.arrays import F64, I64

from .cscan import CScanGrid
from .errors import NdtError


@dataclass(frozen=True)
class Region:
    """One thresholded region of a map.

    Attributes:
        center_2d: (2,) centroid in the map frame [m].
        size_m: (a, b) extents along the principal axes, a ≥ b [m].
        axis_2d: (2,) unit direction of ``a`` in the map frame.
        area_m2: Area [m²] (cells × cell²).
        rows: (K,) row indices of its cells.
        cols: (K,) column indices of its cells.
    """

    center_2d: F64
    size_m: tuple[float, float]
    axis_2d: F64
    area_m2: float
    rows: I64
    cols: I64


def threshold_mask(
    grid: CScanGrid, *, below: float | None = None, above: float | None = None
) -> np.ndarray:
    """Cells (H, W) with a finite value ``< below`` or ``>= above``."""
    v = grid.image
    fin = np.isfinite(v)
    m = np.zeros(v.shape, dtype=bool)
    if below is not None:
        m |= fin & (np.where(fin, v, np.inf) < below)
    if above is not None:
        m |= fin & (np.where(fin, v, -np.inf) >= above)
    return m


def find_regions(grid: CScanGrid, mask: ArrayLike, *, min_area_m2: float = 1e-4) -> list[Region]:
    """Connected regions (4-neighbour) of ``mask`` (H, W) on ``grid``, largest first.

    Raises:
        NdtError: A mask of another shape.
    """
    m = np.asarray(mask, dtype=bool)
    if m.shape != grid.image.shape:
        raise NdtError(f"mask shape {m.shape} is not the grid's {grid.image.shape}", field="mask")
    labels, n = ndimage.label(m)
    if n == 0:
        return []
    cell = grid.cell_m
    sizes = np.bincount(labels.ravel(), minlength=n + 1)
    out: list[Region] = []
    for lab in np.nonzero(sizes * cell * cell >= min_area_m2)[0]:
        if lab == 0:
            continue
        rows, cols = np.nonzero(labels == lab)
        xy = np.column_stack(
            [grid.origin_m[0] + (cols + 0.5) * cell, grid.origin_m[1] + (rows + 0.5) * cell]
        )
        c = xy.mean(axis=0)
        d = xy - c
        if len(xy) > 1:
            _, vec = np.linalg.eigh(d.T @ d)
            ax = vec[:, 1]
        else:
            ax = np.array([1.0, 0.0])
        perp = np.array([-ax[1], ax[0]])
        a = float(np.ptp(d @ ax)) + cell
        b = float(np.ptp(d @ perp)) + cell
        if b > a:
            a, b, ax = b, a, perp
        out.append(
            Region(
                center_2d=c,
                size_m=(a, b),
                axis_2d=np.asarray(ax, dtype=np.float64),
                area_m2=float(len(rows) * cell * cell),
                rows=rows.astype(np.int64),
                cols=cols.astype(np.int64),
            )
        )
    out.sort(key=lambda r: -r.area_m2)
    return out
