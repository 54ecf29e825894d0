"""CSFA runs in the simulated (MuJoCo) cell against the true part (slow: a minute or two each).

Reachable true surface: the part mesh sampled uniformly (seeded), kept where the outward
normal faces up (n_z > 0.3: the top skin, not the panel's edges) and where the CSFA could
record it (:func:`sim.csfa_run.measurable_reachable`): an admissible configuration (IK,
joint ranges, the run's collision rule :func:`cell_collision_rule`) puts the tool on it
along its true normal at the run's stand-off and all three lasers then hit the part in
their window (the edge band where a beam falls off cannot be measured).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from backend.csfa import CsfaConfig, CsfaResult
from sim.cell import SimCell
from sim.csfa_run import (
    cell_collision_rule,
    csfa_cell,
    measurable_reachable,
    run_in_cell,
    truth_errors,
)

pytestmark = pytest.mark.slow


def reachable_samples(cell: SimCell, cfg: CsfaConfig, q_ref: Any, n: int = 4000) -> Any:
    """True surface samples (M, 3) the tool can reach and measure (see module docstring)."""
    pts, face = trimesh.sample.sample_surface(cell.mesh_base, n, seed=7)
    nrm = cell.true_normals_base(pts)
    up = cell.mesh_base.face_normals[face][:, 2] > 0.3
    pts, nrm = pts[up], nrm[up]
    ok = measurable_reachable(cell, pts, nrm, cfg, q_ref, free=cell_collision_rule(cell))
    return pts[ok]


def coverage(samples: Any, res: CsfaResult, spacing: float) -> float:
    d, _ = cKDTree(res.p).query(samples)
    return float(np.mean(d <= 0.75 * spacing))


def run(scene: str, start: list[float], **kw: Any) -> tuple[SimCell, CsfaConfig, CsfaResult]:
    cell = csfa_cell(scene, 0, seed=1, start_point=start)
    cfg = CsfaConfig(**kw)
    return cell, cfg, run_in_cell(cell, start, config=cfg)


def test_aerofoil_30mm_covers_reachable_surface_accurately() -> None:
    cell, cfg, res = run("aerofoil", [0.8, 0.0, 0.21], spacing_m=0.03, reference=(0.0, 1.0, 0.0))
    err = truth_errors(cell, res.p, res.n)
    cov = coverage(reachable_samples(cell, cfg, res.q[0]), res, cfg.spacing_m)
    print(f"aerofoil: n={len(res.p)} sim={res.sim_time_s:.0f}s cov={cov:.4f} {err}")
    assert res.stopped_because == "complete"
    # measured on the move: 1035 points, 396 s simulated (632 s stopping at every point),
    # 0.050 mm, 0.26°, coverage 0.997
    assert res.sim_time_s < 400.0
    assert err["dist_max_m"] < 5.5e-5
    assert err["normal_err_max_deg"] < 0.3
    assert cov >= 0.99


def test_bowl_eq_3_11b_voxel_covers_voxel_equal_spacing_stops_early() -> None:
    """Thesis Fig. 3.13 on the concave bowl (κ = 1/0.35 m): the Eq. 3.11b voxel fills it,
    voxel = spacing leaves most of it unfound."""
    start = [0.75, 0.0, 0.05]
    cell, cfg, res = run("bowl", start, spacing_m=0.04, kappa_max=3.0)
    _, _, res2 = run("bowl", start, spacing_m=0.04, kappa_max=3.0, voxel_m=0.04)
    samples = reachable_samples(cell, cfg, res.q[0])
    cov, cov2 = coverage(samples, res, 0.04), coverage(samples, res2, 0.04)
    print(
        f"bowl: Eq.3.11b voxel={res.voxel_m:.4f} n={len(res.p)} cov={cov:.4f}; "
        f"voxel=spacing n={len(res2.p)} cov={cov2:.4f}"
    )
    assert res.voxel_m == pytest.approx(0.04 * np.sqrt(1 - (3.0 * 0.02) ** 2) / np.sqrt(3))
    assert cov >= 0.99  # measured 1.0000 (215 points)
    # measured 0.955 with 122 points: the fill closes early, leaving gaps between points
    assert cov2 <= 0.985 and len(res2.p) < 0.7 * len(res.p)


def test_holed_plate_never_visits_a_hole_and_rings_them() -> None:
    start = [0.85, -0.2, 0.05]
    cell, cfg, res = run("holed_plate", start, spacing_m=0.04, kappa_max=0.5)
    holes = cell.scene.holes
    pp = cell.to_part(res.p)
    inside = [np.linalg.norm(pp[:, :2] - np.array(h.at[:2]), axis=1) < h.radius for h in holes]
    samples = reachable_samples(cell, cfg, res.q[0])
    cov = coverage(samples, res, cfg.spacing_m)
    sp = cell.to_part(samples)
    ring_cov = []
    for h in holes:  # the annulus of width one spacing around each hole
        r = np.linalg.norm(sp[:, :2] - np.array(h.at[:2]), axis=1)
        ring = samples[(r > h.radius) & (r < h.radius + cfg.spacing_m)]
        ring_cov.append(coverage(ring, res, cfg.spacing_m))
    err = truth_errors(cell, res.p, res.n)
    print(f"holed_plate: n={len(res.p)} cov={cov:.4f} rings={np.round(ring_cov, 4)} {err}")
    assert not np.any(inside)
    assert cov >= 0.99 and min(ring_cov) >= 0.97
    assert err["dist_max_m"] < 1e-4


class _GoesBlind:
    """The cell's lasers until ``after`` reads, then nothing (the part taken away)."""

    def __init__(self, inner: Any, after: int) -> None:
        self.inner, self.after, self.reads = inner, after, 0

    def read(self) -> Any:
        from backend.hardware import LaserReading

        self.reads += 1
        r = self.inner.read()
        if self.reads <= self.after:
            return r
        nan = np.full_like(r.distances_m, np.nan)
        return LaserReading(distances_m=nan, points_tcp=np.full_like(r.points_tcp, np.nan))


def test_losing_the_surface_stops_safely_and_keeps_the_points() -> None:
    from backend.csfa import refine, run_csfa

    start = [0.75, 0.0, 0.05]
    cell = csfa_cell("bowl", 0, seed=1, start_point=start)
    blind = _GoesBlind(cell.lasers, after=150)
    res = run_csfa(cell.robot, blind, cell.tool, start, config=CsfaConfig(spacing_m=0.04))
    assert res.stopped_because == "surface_lost"
    assert 10 <= len(res.p) <= 60
    kept = refine(res, radius_m=0.04 + 0.04 + 0.005)
    # measured 1.07 mm: the patch found before the blackout has one-sided support at its rim
    assert truth_errors(cell, kept.p, kept.n)["dist_max_m"] < 1.5e-3
    # lifted off: the tool ends a safe height above where it was, at rest
    s = cell.robot.state()
    assert np.max(np.abs(s.qd)) < 1e-3
    assert cell.surface_distance(s.T_base_tcp[:3, 3][None])[0] > 0.05
