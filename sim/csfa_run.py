"""CSFA in the simulated (MuJoCo) cell: build the station's cell, run the fill from a start
point, write the output directory with the part's true surface beside it.

The lasers are the cell's HG-C1030 model (10 µm noise, no return outside 30 ± 5 mm);
the robot is the 500 Hz position-controlled arm, so ``t`` and ``sim_time_s`` are its
controller time.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray

from backend.core.arrays import F64
from backend.csfa import (
    ConfigFilter,
    CsfaConfig,
    CsfaResult,
    ProgressFn,
    laser_radius,
    refine,
    run_csfa,
)

from .cell import SimCell, build_cell, reference_configuration
from .faults import Faults
from .scene import Scene, load_scene


def csfa_cell(
    scene: Scene | str,
    station: int | str,
    *,
    seed: int = 0,
    faults: Faults | None = None,
    start_point: ArrayLike | None = None,
) -> SimCell:
    """The station's cell with the arm turned to face the start point."""
    sc = scene if isinstance(scene, Scene) else load_scene(str(scene))
    q0 = None if start_point is None else reference_configuration(start_point)
    return build_cell(sc, station, q0=q0, seed=seed, faults=faults)


def run_in_cell(
    cell: SimCell,
    start_point: ArrayLike,
    *,
    config: CsfaConfig,
    start_normal: ArrayLike = (0.0, 0.0, 1.0),
    on_progress: ProgressFn | None = None,
    should_stop: Callable[[], bool] | None = None,
    free: ConfigFilter | None = None,
) -> CsfaResult:
    """Run the CSFA on the cell (collision rule: ``free``, default
    :func:`cell_collision_rule`) and refine the points over all laser hits."""
    res = run_csfa(
        cell.robot,
        cell.lasers,
        cell.tool,
        start_point,
        start_normal=start_normal,
        config=config,
        on_progress=on_progress,
        should_stop=should_stop,
        free=cell_collision_rule(cell) if free is None else free,
    )
    radius = config.fit_radius_m or config.spacing_m + laser_radius(cell.tool) + 0.005
    return refine(res, radius_m=radius, reference=config.reference)


def write_truth(cell: SimCell, out: Path | str) -> None:
    """``truth/part_base.ply``: the true part surface in the base frame (as a capture)."""
    d = Path(out) / "truth"
    d.mkdir(parents=True, exist_ok=True)
    cell.mesh_base.export(d / "part_base.ply")


def truth_errors(cell: SimCell, p: F64, n: F64) -> dict[str, Any]:
    """Distances [m] of points to the true surface and normal errors [deg]."""
    if len(p) == 0:
        return {"dist_max_m": None, "normal_err_max_deg": None}
    dist = cell.surface_distance(p)
    nt = cell.true_normals_base(p)
    ang = np.degrees(np.arccos(np.clip(np.sum(nt * n, axis=1), -1.0, 1.0)))
    return {
        "dist_max_m": float(dist.max()),
        "dist_p99_m": float(np.quantile(dist, 0.99)),
        "normal_err_max_deg": float(ang.max()),
        "normal_err_p99_deg": float(np.quantile(ang, 0.99)),
    }


def cell_collision_rule(
    cell: SimCell, *, margin_m: float = 0.01, spacing_m: float = 0.01, reach_m: float = 1.5
) -> ConfigFilter:
    """Robot + tool against the cell's fixed obstacles (table, supports, floor) and itself.

    What the cell description knows, not the unknown part: the part is kept clear by the
    CSFA's own rules (the joint-motion limit and the safe point). The obstacles are
    sampled every ``spacing_m`` within ``reach_m`` of the base.
    """
    from backend.planning import CollisionChecker

    pts = []
    for mesh in cell.world.scene_meshes_in_base(cell.station)[1:]:
        n = int(min(mesh.area / spacing_m**2, 2_000_000))
        p, _ = trimesh.sample.sample_surface(mesh, max(n, 100), seed=0)
        pts.append(p[np.linalg.norm(p, axis=1) < reach_m])
    checker = CollisionChecker(np.concatenate(pts), tool=cell.tool, margin_m=margin_m)

    def free(q: F64) -> NDArray[np.bool_]:
        return checker.free(q)

    return free


def measurable_reachable(
    cell: SimCell,
    points: ArrayLike,
    normals: ArrayLike,
    config: CsfaConfig,
    q_ref: ArrayLike,
    *,
    free: ConfigFilter | None = None,
) -> NDArray[np.bool_]:
    """(M,) True where the CSFA could record a true surface point: an admissible
    configuration (IK, joint ranges, ``free``) puts the tool on it along its true normal at
    the stand-off, and all three lasers then hit the part inside their window.

    The reference set of the coverage figures: the part's edge band where a beam falls
    off the part cannot be measured however the robot reaches it.
    """
    from backend.core.transforms import invert_T
    from backend.csfa import choose_configurations, tool_pose

    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    N = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    if len(P) == 0:
        return np.zeros(0, dtype=bool)
    T = np.stack(
        [tool_pose(p, n, config.reference, config.standoff_m) for p, n in zip(P, N, strict=True)]
    )
    ok = np.isfinite(choose_configurations(T, q_ref, cell.tool, free=free).motion)
    T_tcp_laser = invert_T(cell.tool.T_flange_tcp)[None] @ cell.tool.T_flange_laser
    T_cell = cell.world.T_cell_base[cell.station] @ T  # (M, 4, 4) tcp in the cell
    L = T_cell[:, None] @ T_tcp_laser[None]  # (M, 3, 4, 4)
    hits = cell.world.cast(L[..., :3, 3].reshape(-1, 3), L[..., :3, 2].reshape(-1, 3))
    t = hits.t.reshape(len(P), -1)
    on_part = hits.geometry.reshape(len(P), -1) == 0
    tol = cell.tool.laser_range_tolerance - 1e-4
    seen = np.all(on_part & (np.abs(t - cell.tool.laser_range) < tol), axis=1)
    return np.asarray(ok & seen)
