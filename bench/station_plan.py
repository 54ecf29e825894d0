"""A station planned end to end with the real planner, for benchmarks, tests and examples.

:func:`plan_station_roi` takes a simulated capture of a station (``sim.capture``), draws
an operator's rectangle of about ``W × H`` m of surface around the image centre and runs
``backend.planning.plan.make_plan`` on it through the capture-format round trip (what
the service's ``plan`` job does). It lives outside ``sim/`` because it runs the planner:
the simulator stays a model of the cell, not a client of the backend's stages.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from backend.core.arrays import F64
from backend.perception import Roi, load_capture, rectangle
from backend.planning import make_plan
from sim.capture import Capture, capture_station, write_capture
from sim.scene import Scene


@dataclass(frozen=True)
class PlannedRoi:
    """A plan made by ``backend.planning`` from a simulated capture of a station.

    Attributes:
        plan: The ``plan.json`` document.
        capture: The simulated capture the plan was made from.
        roi_polygon_px: The operator's rectangle (4, 2) [px].
        size_m: Requested surface extent (width, height) [m].
        plan_time_s: Wall time of the planner [s].
    """

    plan: dict[str, Any]
    capture: Capture
    roi_polygon_px: F64
    size_m: tuple[float, float]
    plan_time_s: float


def plan_station_roi(
    scene: Scene | str,
    station: int | str,
    size_m: tuple[float, float],
    *,
    distance_m: float = 1.0,
    center_px: tuple[float, float] | None = None,
    look_at: Any = None,
    seed: int = 0,
    **plan_options: Any,
) -> PlannedRoi:
    """Capture a station (``sim.capture.capture_station``) and plan an ROI of about
    ``size_m`` of surface around the image centre with the real planner
    (``backend.planning.plan.make_plan``, through the capture-format round trip).

    Args:
        scene: Scene or name.
        station: Station index or name.
        size_m: Surface extent (width along image u, height along v) [m].
        distance_m: Camera stand-off of the capture [m].
        center_px: ROI centre (u, v) [px]; default the image centre.
        look_at: Point (part frame) the capture looks at; default the station's own.
        seed: Capture noise seed.
        **plan_options: Passed to ``make_plan`` (spacing_m, step_m, …).
    """
    sim_cap = capture_station(scene, station, look_at=look_at, distance=distance_m, seed=seed)
    with tempfile.TemporaryDirectory() as tmp:
        write_capture(sim_cap, tmp)
        cap = load_capture(tmp)
    z = float(np.median(cap.depth_m[cap.depth_m > 0]))
    f = float(cap.intrinsics.K[0, 0])
    w, h = size_m[0] * f / z, size_m[1] * f / z
    cu, cv = center_px or (cap.intrinsics.width / 2, cap.intrinsics.height / 2)
    poly = rectangle(cu - w / 2, cv - h / 2, cu + w / 2, cv + h / 2)
    t0 = time.perf_counter()
    plan = make_plan(cap, Roi((poly,)), seed=seed, **plan_options)
    return PlannedRoi(
        plan.to_dict(),
        sim_cap,
        poly,
        (float(size_m[0]), float(size_m[1])),
        time.perf_counter() - t0,
    )


__all__ = ["PlannedRoi", "plan_station_roi"]
