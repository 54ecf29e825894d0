"""The simulated cell's contact surface covers every part point the probe can reach.

A plan may put the probe anywhere the arm reaches (the planner checks IK, not the cell's
contact patch); where the MuJoCo height field has no tile the probe passes through the
part and coupling finds nothing (``coupling_failed``).
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from backend.core.transforms import invert_T, transform_points
from backend.robot import ik_tcp
from sim.physics import build_physics
from sim.scene import load_scene
from sim.world import build_world


def _normal_poses(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Tool poses (N, 4, 4) pressing along the inward normal at each point."""
    T = np.repeat(np.eye(4)[None], len(points), axis=0)
    for k, (p, n) in enumerate(zip(points, normals, strict=True)):
        z = -n / np.linalg.norm(n)
        x = np.cross([0.0, 0.0, 1.0], z)
        x = x / np.linalg.norm(x) if np.linalg.norm(x) > 1e-6 else np.array([1.0, 0.0, 0.0])
        T[k, :3, :3] = np.column_stack([x, np.cross(z, x), z])
        T[k, :3, 3] = p
    return T


@pytest.mark.parametrize("station", [0, 1, 2])
def test_every_reachable_part_point_has_contact_surface(station: int) -> None:
    scene = load_scene("hull_section")
    mesh = build_world(scene).part_mesh_in_base(station)
    pts, faces = trimesh.sample.sample_surface(mesh, 4000, seed=station)
    normals = mesh.face_normals[faces]
    # reachable with the probe on the normal (any tool yaw: try four)
    reach = np.zeros(len(pts), dtype=bool)
    T = _normal_poses(pts, normals)
    for yaw in (0.0, np.pi / 2, np.pi, -np.pi / 2):
        c, s = np.cos(yaw), np.sin(yaw)
        Rz = np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
        reach |= ik_tcp(T @ Rz).valid.any(axis=1)
    assert reach.sum() > 500
    hf = build_physics(scene, station).heightfield
    assert hf is not None
    loc = transform_points(invert_T(hf.T_base_patch), pts[reach])
    hx, hy = hf.half_size
    nrow, ncol = hf.heights.shape
    j = np.floor((loc[:, 0] + hx) / (2 * hx) * (ncol - 1)).astype(int)
    i = np.floor((loc[:, 1] + hy) / (2 * hy) * (nrow - 1)).astype(int)
    inside = (j >= 0) & (j < ncol - 1) & (i >= 0) & (i < nrow - 1)
    assert inside.all(), f"{(~inside).sum()} reachable points lie beyond the contact patch"
    # every corner of the cell under the point met the part (a tile lies there), unless
    # the point is within a cell of a hole's rim or the part's edge
    ok = hf.hit[i, j] | hf.hit[i + 1, j + 1] | hf.hit[i, j + 1] | hf.hit[i + 1, j]
    assert ok.mean() > 0.995
