"""The ``roi.json`` document model: operator polygons on the capture's colour image.

``{"polygons": [[[u, v], ...], ...]}`` in pixel coordinates of the colour image (u =
column, v = row; the pixel centre at integer coordinates). Written by the viewer and
``bench``/``examples``, read by ``backend.perception.roi.parse_roi`` (which turns it into a
mask by the even-odd rule).
"""

from __future__ import annotations

import numpy as np
from pydantic import ConfigDict, Field, field_validator

from ._document import Document

MIN_AREA_PX2 = 1.0
"""Smallest polygon area [px²] a region may have."""


class RoiDocument(Document):
    """``roi.json``: one or more polygons of ≥ 3 finite ``[u, v]`` vertices [px]."""

    # NaN passes the parser so that the validator below names the vertex.
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=True)

    polygons: list[list[list[float]]] = Field(
        min_length=1,
        description="Polygons in drawing order, each a list of [u, v] vertices [px]; a "
        "pixel is selected when an odd number of polygons cover its centre.",
    )

    @field_validator("polygons")
    @classmethod
    def _check(cls, polys: list[list[list[float]]]) -> list[list[list[float]]]:
        for i, poly in enumerate(polys):
            if len(poly) < 3:
                raise ValueError(f"polygon {i} has {len(poly)} vertices; at least 3 are needed")
            for j, vertex in enumerate(poly):
                if len(vertex) != 2:
                    raise ValueError(
                        f"polygon {i} vertex {j} must be [u, v], got {len(vertex)} numbers"
                    )
                if not all(np.isfinite(vertex)):
                    raise ValueError(f"polygon {i} vertex {j} is not finite")
            a = np.asarray(poly, dtype=float)
            x, y = a[:, 0], a[:, 1]
            area = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
            if area < MIN_AREA_PX2:
                raise ValueError(
                    f"polygon {i} encloses {area:.2f} px²; it must cover >= {MIN_AREA_PX2:g} px²"
                )
        return polys
