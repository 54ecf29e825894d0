"""Filled C-scans: each A-scan's value painted over the probe's face on a regular grid.

The probe reads through a square face (25 × 25 mm for the conformable wedge); its A-scans
are fired every few millimetres along raster lines that lie up to a face width apart. Each
A-scan's value covers the grid cells whose centres lie under its face (a square about the
probe centre, turned with the probe's x axis); where faces overlap, one rule decides:
``nearest`` (the A-scan whose centre is nearest the cell centre: a Voronoi fill clipped to
the faces, so a reflector's edge lies half-way between the A-scans that see and miss it),
``max`` or ``min``. Cells under no face stay NaN (un-scanned). ``count`` is how many faces
cover each cell.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from .cscan import CScanGrid
from .errors import NdtError

Resolve = Literal["nearest", "max", "min"]


def footprint_grid(
    points_2d: ArrayLike,
    values: ArrayLike,
    cell_m: float,
    *,
    face_m: float | tuple[float, float],
    origin_m: ArrayLike,
    shape: tuple[int, int],
    x_axes_2d: ArrayLike | None = None,
    resolve: Resolve = "nearest",
) -> CScanGrid:
    """Paint values (one per A-scan) over the probe face on a grid.

    Args:
        points_2d: (N, 2) probe centres in the map frame [m].
        values: (N,) values. With ``nearest`` a NaN value wins its cells too (the cell is
            scanned but the gate found nothing); ``max``/``min`` skip NaN.
        cell_m: Cell edge [m], > 0.
        face_m: Probe face edge [m] (square) or (length along the probe x, width).
        origin_m: (2,) lower corner of cell (0, 0) [m].
        shape: (H, W) grid size; row i ↔ y, column j ↔ x.
        x_axes_2d: (N, 2) the probe's x axis in the map frame (normalised here); default
            the map x axis.
        resolve: Overlap rule.

    Returns:
        :class:`~backend.ndt.CScanGrid` (NaN = under no face, or a NaN ``nearest`` value).

    Raises:
        NdtError: Bad shapes, sizes or rule.
    """
    if not cell_m > 0.0:
        raise NdtError(f"cell_m must be > 0, got {cell_m}", field="cell_m")
    fx, fy = (face_m, face_m) if isinstance(face_m, int | float) else face_m
    if not (fx > 0.0 and fy > 0.0):
        raise NdtError(f"face_m must be > 0, got {face_m}", field="face_m")
    if resolve not in ("nearest", "max", "min"):
        raise NdtError(
            f"resolve must be 'nearest', 'max' or 'min', got {resolve!r}", field="resolve"
        )
    p = np.asarray(points_2d, dtype=np.float64).reshape(-1, 2)
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    if v.shape[0] != p.shape[0]:
        raise NdtError(f"points_2d has {p.shape[0]} rows, values {v.shape[0]}", field="values")
    origin = np.asarray(origin_m, dtype=np.float64).reshape(2)
    h, w = int(shape[0]), int(shape[1])
    if x_axes_2d is None:
        ax = np.tile([1.0, 0.0], (len(p), 1))
    else:
        ax = np.asarray(x_axes_2d, dtype=np.float64).reshape(-1, 2)
        if ax.shape[0] != p.shape[0]:
            raise NdtError(
                f"x_axes_2d must be ({p.shape[0]}, 2), got {ax.shape}", field="x_axes_2d"
            )
        n = np.linalg.norm(ax, axis=1, keepdims=True)
        ax = np.where(n > 1e-12, ax / np.where(n > 1e-12, n, 1.0), [1.0, 0.0])
    ok = np.all(np.isfinite(p), axis=1)
    if resolve != "nearest":
        ok &= np.isfinite(v)
    p, v, ax = p[ok], v[ok], ax[ok]
    flat_all = np.zeros(0, dtype=np.int64)
    count = np.zeros(h * w, dtype=np.int64)
    img = np.full(h * w, np.nan)
    if len(p) and h > 0 and w > 0:
        r = 0.5 * float(np.hypot(fx, fy))
        k = int(np.ceil(r / cell_m)) + 1
        di, dj = np.meshgrid(np.arange(-k, k + 1), np.arange(-k, k + 1), indexing="ij")
        di_f, dj_f = di.ravel(), dj.ravel()
        flats, keys, vals = [], [], []
        for s in range(0, len(p), 4096):  # bounds memory: 4096 × (2k+1)² candidates
            ps, vs, axs = p[s : s + 4096], v[s : s + 4096], ax[s : s + 4096]
            c = np.floor((ps - origin) / cell_m).astype(np.int64)
            col = c[:, 0:1] + dj_f[None, :]
            row = c[:, 1:2] + di_f[None, :]
            dx = origin[0] + (col + 0.5) * cell_m - ps[:, 0:1]
            dy = origin[1] + (row + 0.5) * cell_m - ps[:, 1:2]
            u = dx * axs[:, 0:1] + dy * axs[:, 1:2]
            t = -dx * axs[:, 1:2] + dy * axs[:, 0:1]
            inside = (
                (np.abs(u) <= 0.5 * fx)
                & (np.abs(t) <= 0.5 * fy)
                & (row >= 0)
                & (row < h)
                & (col >= 0)
                & (col < w)
            )
            flats.append((row * w + col)[inside])
            vv = np.broadcast_to(vs[:, None], inside.shape)[inside]
            vals.append(vv)
            if resolve == "nearest":
                keys.append((dx * dx + dy * dy)[inside])
            else:
                keys.append(-vv if resolve == "max" else vv)
        flat_all = np.concatenate(flats)
        key = np.concatenate(keys)
        val = np.concatenate(vals)
        count = np.bincount(flat_all, minlength=h * w)
        order = np.lexsort((key, flat_all))
        f_sorted = flat_all[order]
        first = np.ones(len(f_sorted), dtype=bool)
        first[1:] = f_sorted[1:] != f_sorted[:-1]
        img[f_sorted[first]] = val[order][first]
    return CScanGrid(
        image=img.reshape(h, w), origin_m=origin, cell_m=float(cell_m), count=count.reshape(h, w)
    )
