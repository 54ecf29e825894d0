"""What a plan covers and how long its scan takes.

Owns the scan's segments after rejections and transfers (:func:`plan_segments`), where
the contact path breaks (:func:`contact_path_breaks`), the share of the region the probe
passes over (:func:`region_coverage`) and the duration estimate
(:func:`estimate_duration` under an :class:`ExecutionModel`). Positions are in the base
frame [m], times [s].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from backend.core.arrays import F64
from backend.perception import PixelCloud

from .approach import Approach
from .transfers import Transfer


@dataclass(frozen=True)
class ExecutionModel:
    """What the duration estimate assumes of the executor (``backend.control.ScanConfig``'s
    defaults), SI.

    Attributes:
        speed_m_s: Tcp speed along the sweeps [m/s].
        couple_speed_m_s: Force-guarded descent speed [m/s].
        lift_speed_m_s: Mean speed of a lift along the tool axis [m/s].
        settle_s: Force settling after each coupling [s].
    """

    speed_m_s: float = 0.03
    couple_speed_m_s: float = 0.01
    lift_speed_m_s: float = 0.02
    settle_s: float = 0.3


def plan_segments(
    raster_segment: NDArray[np.int64], idx: NDArray[np.int64], transfers: tuple[Transfer, ...]
) -> NDArray[np.int64]:
    """Renumber segments of kept waypoints; a gap left by a rejected waypoint and a
    transfer split one."""
    if idx.size == 0:
        return np.zeros(0, dtype=np.int64)
    new = np.r_[True, (np.diff(idx) != 1) | (np.diff(raster_segment[idx]) != 0)]
    for t in transfers:
        new[t.before] = True
    return np.cumsum(new).astype(np.int64) - 1


def contact_path_breaks(n: int, transfers: tuple[Transfer, ...]) -> NDArray[np.bool_]:
    """(n,) True where the step into kept waypoint k is not made in contact (k = 0 and
    every transfer's ``before``)."""
    brk = np.zeros(n, dtype=bool)
    if n:
        brk[0] = True
    for t in transfers:
        brk[t.before] = True
    return brk


def region_coverage(
    cloud: PixelCloud,
    region: NDArray[np.bool_],
    points: F64,
    breaks: NDArray[np.bool_],
    radius_m: float,
    *,
    stride_px: int = 4,
) -> float:
    """Share of the region's captured surface within ``radius_m`` of the contact path.

    Args:
        cloud: The capture's cloud.
        region: (H, W) selected pixels.
        points: (K, 3) kept waypoints in order.
        breaks: (K,) True where the path is not continued in contact into waypoint k.
        radius_m: Half the probe aperture [m].
        stride_px: Pixel subsampling of the region.
    """
    sub = np.zeros_like(region)
    sub[::stride_px, ::stride_px] = region[::stride_px, ::stride_px]
    pts = cloud.points[cloud.in_mask(sub)]
    if pts.shape[0] == 0:
        return 0.0
    if points.shape[0] == 0:
        return 0.0
    # the polyline sampled at ≤ 2 mm: the distance to it is exact to 1 mm
    samples = [points[:1]]
    for k in range(1, points.shape[0]):
        if breaks[k]:
            samples.append(points[k : k + 1])
            continue
        d = float(np.linalg.norm(points[k] - points[k - 1]))
        m = max(int(np.ceil(d / 0.002)), 1)
        t = np.linspace(0.0, 1.0, m + 1)[1:, None]
        samples.append(points[k - 1] + t * (points[k] - points[k - 1]))
    S = np.concatenate(samples)
    d, _ = cKDTree(S).query(pts, k=1, distance_upper_bound=radius_m + 0.002)
    return float(np.mean(d <= radius_m + 0.001))


def estimate_duration(
    approach: Approach | None,
    points: F64,
    breaks: NDArray[np.bool_],
    transfers: tuple[Transfer, ...],
    model: ExecutionModel,
) -> dict[str, float]:
    """The scan's estimated duration [s] by part: approach, sweeps, transfers (lift,
    joint move, descent and settling), total."""
    step = np.r_[0.0, np.linalg.norm(np.diff(points, axis=0), axis=1)]
    sweep = float(step[~breaks].sum()) / model.speed_m_s
    first_standoff = approach.standoff_m if approach is not None else 0.0
    couple0 = first_standoff / model.couple_speed_m_s + model.settle_s
    moves = sum(t.duration_s for t in transfers)
    ups = sum(t.standoff_m / model.lift_speed_m_s for t in transfers)
    downs = sum(t.standoff_m / model.couple_speed_m_s + model.settle_s for t in transfers)
    ap = approach.duration_s if approach is not None else 0.0
    out = {
        "approach_s": ap + couple0,
        "sweeps_s": sweep,
        "transfers_s": moves + ups + downs,
    }
    out["total_s"] = sum(out.values())
    return {k: round(v, 3) for k, v in out.items()}
