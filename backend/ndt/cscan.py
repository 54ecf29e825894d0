"""C-scan images: scattered per-position gate values binned onto a regular grid."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import NdtError


@dataclass(frozen=True)
class CScanGrid:
    """A C-scan image.

    Attributes:
        image: (H, W) values; row i spans y ∈ [y0 + i·cell, y0 + (i+1)·cell), column j
            spans x likewise; NaN where nothing was measured.
        origin_m: (2,) (x0, y0) of the lower corner of cell (0, 0) [m].
        cell_m: Cell edge [m].
        count: (H, W) number of samples binned into each cell.
    """

    image: NDArray[np.float64]
    origin_m: NDArray[np.float64]
    cell_m: float
    count: NDArray[np.int64]

    def cell_centers(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Cell-centre coordinates: x (W,) and y (H,) [m]."""
        h, w = self.image.shape
        x = self.origin_m[0] + (np.arange(w) + 0.5) * self.cell_m
        y = self.origin_m[1] + (np.arange(h) + 0.5) * self.cell_m
        return x, y

    def cell_of(self, points_2d: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """(row, col) indices (N,) of points (N, 2); may fall outside the image."""
        p = np.asarray(points_2d, dtype=np.float64).reshape(-1, 2)
        ij = np.floor((p - self.origin_m) / self.cell_m).astype(np.int64)
        return ij[:, 1], ij[:, 0]


def cscan_grid(
    points_2d: ArrayLike,
    values: ArrayLike,
    cell_m: float,
    *,
    origin_m: ArrayLike | None = None,
    shape: tuple[int, int] | None = None,
    reduce: Literal["mean", "max", "min"] = "mean",
) -> CScanGrid:
    """Bin scattered values (one per probe position) into an image.

    Args:
        points_2d: (N, 2) probe positions in a 2D frame of the surface [m] (e.g. the
            scan plane, or a surface parameterisation).
        values: (N,) gate values (amplitude, TOF, depth); NaN values are ignored.
        cell_m: Cell edge [m], > 0.
        origin_m: (2,) lower corner; default the minimum of the points.
        shape: (H, W); default just large enough for every point.
        reduce: How several values in one cell combine.

    Returns:
        :class:`CScanGrid` with NaN in cells without a finite value.

    Raises:
        NdtError: On bad shapes or a non-positive cell size.
    """
    if not cell_m > 0.0:
        raise NdtError(f"cell_m must be > 0, got {cell_m}", field="cell_m")
    p = np.asarray(points_2d, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] != v.shape[0]:
        raise NdtError(
            f"points_2d must be (N, 2) and values (N,), got {p.shape} and {v.shape}",
            field="points_2d",
        )
    origin = p.min(axis=0) if origin_m is None else np.asarray(origin_m, dtype=np.float64)
    if origin.shape != (2,):
        raise NdtError(f"origin_m must have shape (2,), got {origin.shape}", field="origin_m")
    ij = np.floor((p - origin) / cell_m + 1e-9).astype(np.int64)
    if shape is None:
        h = int(ij[:, 1].max()) + 1 if p.shape[0] else 0
        w = int(ij[:, 0].max()) + 1 if p.shape[0] else 0
    else:
        h, w = shape
    keep = np.isfinite(v) & (ij[:, 0] >= 0) & (ij[:, 0] < w) & (ij[:, 1] >= 0) & (ij[:, 1] < h)
    flat = ij[keep, 1] * w + ij[keep, 0]
    vk = v[keep]
    count = np.bincount(flat, minlength=h * w)
    if reduce == "mean":
        acc = np.bincount(flat, weights=vk, minlength=h * w)
        with np.errstate(invalid="ignore", divide="ignore"):
            img = acc / count
    elif reduce in ("max", "min"):
        fill = -np.inf if reduce == "max" else np.inf
        img = np.full(h * w, fill)
        (np.maximum if reduce == "max" else np.minimum).at(img, flat, vk)
    else:
        raise NdtError(f"reduce must be 'mean', 'max' or 'min', got {reduce!r}", field="reduce")
    img = np.where(count > 0, img, np.nan)
    return CScanGrid(
        image=img.reshape(h, w),
        origin_m=origin,
        cell_m=float(cell_m),
        count=count.reshape(h, w),
    )
