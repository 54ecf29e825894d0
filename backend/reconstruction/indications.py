"""Indications of a scan: thresholded regions of its maps, placed on the surface.

``indications.json`` (docs/scan-format.md)::

    {"frame": "base", "T_base_map": ..., "rules": {...}, "gates": {...},
     "indications": [{"id", "map", "p": [x, y, z], "p_map": [x, y], "size_m": [a, b],
                      "axis_base": [..], "area_m2", "depth_m", "remaining_thickness_m",
                      "amplitude_fsh"}]}

``p`` is the region's centroid in the map plane lifted onto the scanned surface (the mean
height, along the map normal, of the nearest probe centres, which ride on the surface).
``depth_m`` is the median depth of the first echo over the region (the reflector's depth),
``remaining_thickness_m`` its 10th percentile (the thinnest sound wall over it, robust to a
stray A-scan); over a back-drilled region both are the wall left, over a delamination
the laminate above it. ``amplitude_fsh`` is the largest defect-gate echo [% FSH].
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree

from backend.core.arrays import F64
from backend.ndt import CScanGrid, GateSet, find_regions, threshold_mask

from .surface_map import SurfaceFrame


@dataclass(frozen=True)
class IndicationRules:
    """When a map calls an indication.

    Attributes:
        maps: Maps searched (``thickness``: thinner than ``1 − thinning`` × the map's
            median; ``amplitude``: at or above the defect gate's threshold [% FSH]).
        thinning: Fraction of the nominal thickness lost that is called.
        min_area_m2: Smallest region called [m²] (about the probe face; single A-scans
            over noise or an edge are not).
    """

    maps: tuple[str, ...] = ("thickness", "amplitude")
    thinning: float = 0.1
    min_area_m2: float = 4e-4

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _nan_stat(v: F64, q: float) -> float | None:
    v = v[np.isfinite(v)]
    return float(np.percentile(v, q)) if v.size else None


def find_indications(
    grids: dict[str, CScanGrid],
    frame: SurfaceFrame,
    probe_points_base: ArrayLike,
    gates: GateSet,
    rules: IndicationRules | None = None,
) -> tuple[list[dict[str, Any]], np.ndarray | None]:
    """Indications of the maps and a label image (H, W) (0 = none, k = indication id k).

    Args:
        grids: Map kind → grid (one grid geometry).
        frame: The map frame.
        probe_points_base: (M, 3) probe centres [m] (surface heights for the centres).
        gates: The resolved gate set the maps were made with.
        rules: Thresholds.
    """
    r = rules or IndicationRules()
    pts = np.asarray(probe_points_base, dtype=np.float64).reshape(-1, 3)
    p2 = frame.to_2d(pts)
    height = (pts - frame.T_base_map[:3, 3]) @ frame.normal_base
    tree = cKDTree(p2) if len(p2) else None
    out: list[dict[str, Any]] = []
    labels: np.ndarray | None = None
    thick = grids.get("thickness")
    amp = grids.get("amplitude")
    for kind in r.maps:
        g = grids.get(kind)
        if g is None:
            continue
        if kind == "thickness":
            nominal = _nan_stat(g.image, 50)
            if nominal is None:
                continue
            mask = threshold_mask(g, below=(1.0 - r.thinning) * nominal)
        elif kind == "amplitude":
            thr = gates.defect.threshold if gates.defect is not None else None
            if thr is None:
                continue
            mask = threshold_mask(g, above=thr)
        else:
            continue
        if labels is None:
            labels = np.zeros(g.image.shape, dtype=np.int64)
        for reg in find_regions(g, mask, min_area_m2=r.min_area_m2):
            h = 0.0
            if tree is not None:
                _, idx = tree.query(reg.center_2d, k=min(8, len(p2)))
                h = float(np.mean(height[np.atleast_1d(idx)]))
            p = frame.to_3d(reg.center_2d[None], height_m=h)[0]
            ax = frame.T_base_map[:3, :2] @ reg.axis_2d
            d = thick.image[reg.rows, reg.cols] if thick is not None else np.zeros(0)
            a = amp.image[reg.rows, reg.cols] if amp is not None else np.zeros(0)
            ident = len(out) + 1
            free = labels[reg.rows, reg.cols] == 0
            labels[reg.rows[free], reg.cols[free]] = ident
            out.append(
                {
                    "id": ident,
                    "map": kind,
                    "p": p.tolist(),
                    "p_map": reg.center_2d.tolist(),
                    "size_m": list(reg.size_m),
                    "axis_base": ax.tolist(),
                    "area_m2": reg.area_m2,
                    "depth_m": _nan_stat(d, 50),
                    "remaining_thickness_m": _nan_stat(d, 10),
                    "amplitude_fsh": _nan_stat(a, 100),
                }
            )
    return out, labels
