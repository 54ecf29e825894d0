"""The one colour map of NDT layers: viridis as OpenCV draws it.

Used by the C-scan PNGs, the twin's vertex colours and the operator page, so a value has
the same colour wherever it is shown. The table is OpenCV's ``COLORMAP_VIRIDIS`` (256
levels), read once; a value ``x`` on ``[vmin, vmax]`` takes level
``floor(255 · (x - vmin) / (vmax - vmin))``, exactly as ``cv2.applyColorMap`` colours a
uint8 image of those levels.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike

from backend.core.arrays import U8

NAN_RGB = (128, 128, 128)
"""Default colour of values without data (NaN, ±inf): a grey no viridis level is."""


@lru_cache(maxsize=1)
def viridis_table() -> U8:
    """OpenCV's viridis as a read-only (256, 3) uint8 RGB table, level 0 (dark violet) first."""
    import cv2  # a core dependency; imported here so the NDT maths imports without it

    levels = np.arange(256, dtype=np.uint8)[:, None]
    bgr = cv2.applyColorMap(levels, cv2.COLORMAP_VIRIDIS)[:, 0]
    table = np.ascontiguousarray(bgr[:, ::-1], dtype=np.uint8)
    table.flags.writeable = False
    return table


def colormap(
    values: ArrayLike,
    vmin: float,
    vmax: float,
    *,
    nan_rgb: tuple[int, int, int] = NAN_RGB,
) -> U8:
    """Viridis RGB colours of ``values`` on ``[vmin, vmax]``.

    Args:
        values: Values of any shape ``S``.
        vmin: Value of the first (dark violet) colour; lower values clip to it.
        vmax: Value of the last (yellow) colour; higher values clip to it. When
            ``vmax <= vmin`` the span is taken as 1.
        nan_rgb: Colour of non-finite values (no data).

    Returns:
        (``S``, 3) uint8 RGB colours.
    """
    v = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(v)
    span = vmax - vmin if vmax > vmin else 1.0
    t = np.clip((np.where(finite, v, vmin) - vmin) / span, 0.0, 1.0)
    out = viridis_table()[(t * 255).astype(np.uint8)]
    out[~finite] = nan_rgb
    return out
