"""Operator regions of interest: polygons on the colour image (SPEC §5.2, Fig. 4.6).

``roi.json`` is ``{"polygons": [[[u, v], ...], ...]}`` in pixel coordinates of the
capture's colour image (u = column, v = row; the pixel centre is at integer
coordinates). A pixel is selected when it is covered by an odd number of polygons
(even-odd rule): a polygon drawn inside another cuts a hole, e.g. a port hole.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import ValidationError

from backend.core.arrays import F64
from backend.formats import RoiDocument, first_error

from .errors import RoiError


@dataclass(frozen=True)
class Roi:
    """A region of interest.

    Attributes:
        polygons: Each (K, 2) vertices ``(u, v)`` [px], in drawing order.
    """

    polygons: tuple[F64, ...]

    def to_json(self) -> dict[str, Any]:
        """The ``roi.json`` document (validated by :class:`backend.formats.RoiDocument`)."""
        return RoiDocument(polygons=[p.tolist() for p in self.polygons]).model_dump()

    def mask(self, width: int, height: int) -> NDArray[np.bool_]:
        """(H, W) selected pixels by the even-odd rule; see :func:`roi_mask`."""
        return roi_mask(self, width, height)


def rectangle(u0: float, v0: float, u1: float, v1: float) -> F64:
    """(4, 2) polygon of the axis-aligned rectangle with corners (u0, v0), (u1, v1)."""
    return np.array([[u0, v0], [u1, v0], [u1, v1], [u0, v1]], dtype=np.float64)


def parse_roi(data: bytes | str | dict[str, Any]) -> Roi:
    """Validate an ``roi.json`` document.

    Raises:
        RoiError: naming the polygon/vertex that is wrong.
    """
    try:
        obj = json.loads(data) if isinstance(data, bytes | str) else data
    except json.JSONDecodeError as exc:
        raise RoiError(f"roi.json is not valid JSON: {exc}", field="roi") from exc
    try:
        f = RoiDocument.model_validate(obj)
    except ValidationError as exc:
        loc, msg = first_error(exc)
        raise RoiError(f"roi.{loc}: {msg}" if loc else f"roi: {msg}", field=f"roi.{loc}") from exc
    return Roi(tuple(np.asarray(p, dtype=np.float64) for p in f.polygons))


def load_roi(path: str | Path) -> Roi:
    """Read and validate an ``roi.json`` file."""
    p = Path(path)
    if not p.is_file():
        raise RoiError(f"ROI file {p} does not exist", field="roi")
    return parse_roi(p.read_bytes())


def polygon_mask(polygon: F64, width: int, height: int) -> NDArray[np.bool_]:
    """(H, W) pixels whose centres lie inside ``polygon`` (K, 2) ``(u, v)``."""
    import cv2

    # Sub-pixel vertices (8 fractional bits); OpenCV fills the pixels whose centres the
    # polygon covers, the same convention as the back-projection.
    shift = 8
    pts = np.round(np.asarray(polygon, dtype=np.float64) * (1 << shift)).astype(np.int32)
    pts = np.clip(pts, -(1 << 30) // (1 << shift), (1 << 30) // (1 << shift))
    m = np.zeros((height, width), dtype=np.uint8)
    cv2.fillPoly(m, [pts.reshape(-1, 1, 2)], color=1, lineType=cv2.LINE_8, shift=shift)
    return m.astype(bool)


def roi_mask(roi: Roi, width: int, height: int) -> NDArray[np.bool_]:
    """(H, W) selected pixels: covered by an odd number of polygons (even-odd rule).

    Raises:
        RoiError: if the region selects no pixel of a ``width`` × ``height`` image.
    """
    m = np.zeros((height, width), dtype=bool)
    for poly in roi.polygons:
        m ^= polygon_mask(poly, width, height)
    if not m.any():
        raise RoiError(
            f"the region selects no pixel of the {width}x{height} image; "
            "polygon vertices must lie in 0 <= u < width, 0 <= v < height",
            field="roi.polygons",
        )
    return m
