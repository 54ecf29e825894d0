"""The region editor behind the image board: clicks become polygon vertices in pixels.

Polygons follow SPEC §5.2: the selection is the even-odd union, so a polygon drawn inside
another cuts a hole. The editor is plain state (no viser), so it is tested directly.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from backend.core.arrays import F64
from backend.perception import Roi, RoiError, parse_roi, rectangle

from .errors import RoiEditError


@dataclass
class RoiEditor:
    """Closed polygons plus the one being drawn, all in pixel coordinates ``(u, v)``.

    Attributes:
        width: Image width [px].
        height: Image height [px].
        polygons: Closed polygons, each (K, 2).
        current: Vertices of the open polygon.
    """

    width: int
    height: int
    polygons: list[F64] = field(default_factory=list)
    current: list[tuple[float, float]] = field(default_factory=list)

    def add_vertex(self, u: float, v: float) -> None:
        """Append a vertex to the open polygon (clamped to the image)."""
        uc = float(np.clip(u, 0.0, self.width - 1.0))
        vc = float(np.clip(v, 0.0, self.height - 1.0))
        self.current.append((uc, vc))

    def close(self) -> F64:
        """Close the open polygon and return it (K, 2).

        Raises:
            RoiEditError: with fewer than 3 vertices or an area under 1 px².
        """
        if len(self.current) < 3:
            raise RoiEditError(
                f"a polygon needs at least 3 vertices; {len(self.current)} clicked so far"
            )
        poly = np.asarray(self.current, dtype=np.float64)
        x, y = poly[:, 0], poly[:, 1]
        area = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
        if area < 1.0:
            raise RoiEditError(f"the polygon encloses {area:.2f} px²; it must cover >= 1 px²")
        self.polygons.append(poly)
        self.current = []
        return poly

    def add_rectangle(self, u0: float, v0: float, u1: float, v1: float) -> None:
        """Add a closed rectangle with opposite corners (u0, v0), (u1, v1)."""
        self.current = []
        for u, v in rectangle(u0, v0, u1, v1):
            self.add_vertex(u, v)
        self.close()

    def undo(self) -> None:
        """Remove the last open vertex, or else the last closed polygon."""
        if self.current:
            self.current.pop()
        elif self.polygons:
            self.polygons.pop()

    def clear(self) -> None:
        self.polygons = []
        self.current = []

    @property
    def is_empty(self) -> bool:
        return not self.polygons

    def roi(self) -> Roi:
        """The closed polygons as a validated :class:`Roi`.

        Raises:
            RoiEditError: when no polygon is closed.
        """
        if not self.polygons:
            raise RoiEditError("no region: click at least 3 points on the image and close it")
        return parse_roi(self.to_json())

    def to_json(self) -> dict[str, Any]:
        """The ``roi.json`` document of the closed polygons."""
        return {"polygons": [p.tolist() for p in self.polygons]}

    def mask(self) -> NDArray[np.bool_]:
        """(H, W) selected pixels (even-odd rule); all False when nothing is closed."""
        if not self.polygons:
            return np.zeros((self.height, self.width), dtype=bool)
        try:
            return self.roi().mask(self.width, self.height)
        except RoiError:  # polygons that cancel out (even-odd) select nothing
            return np.zeros((self.height, self.width), dtype=bool)

    def summary(self) -> str:
        """One line for the GUI: polygons, holes by nesting and the open polygon."""
        n = len(self.polygons)
        text = f"{n} polygon{'s' if n != 1 else ''}"
        if n:
            text += f", {int(self.mask().sum())} px selected"
        if self.current:
            text += f"; drawing: {len(self.current)} point{'s' if len(self.current) != 1 else ''}"
        return text
