"""World assembly: MuJoCo kinematics against DH, and the contact surface against the true mesh."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from backend.hardware import ForceTorqueSensor, Robot
from backend.robot import fk, load_tool_calibration
from sim.physics import (
    PhysicsError,
    SimRobot,
    build_physics,
    heightfield_from_mesh,
    surface_distance,
)
from sim.physics.press import surface_frame
from sim.physics.tiles import TileGrid

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


@pytest.fixture(scope="module")
def hull_cell():
    return build_physics("hull_section", 0)


def test_mujoco_fk_matches_dh(hull_cell) -> None:
    cell = hull_cell
    rng = np.random.default_rng(3)
    cal = load_tool_calibration("cw_probe")
    for q in rng.uniform(-np.pi, np.pi, size=(25, 6)):
        cell.set_arm(q, np.zeros(6))
        mujoco.mj_kinematics(cell.model, cell.data)
        T_dh = fk(q)[0]
        assert np.abs(cell.T_base_flange()[:3, 3] - T_dh[:3, 3]).max() < 1e-9
        assert np.abs(cell.T_base_flange()[:3, :3] - T_dh[:3, :3]).max() < 1e-9
        T_tcp = T_dh @ cal.T_flange_tcp
        assert np.abs(cell.T_base_tcp() - T_tcp).max() < 1e-9


def test_heightfield_vertices_lie_on_true_surface(hull_cell) -> None:
    hf = hull_cell.heightfield
    assert hf is not None
    nrow, ncol = hf.heights.shape
    xs = np.linspace(-hf.half_size[0], hf.half_size[0], ncol)
    ys = np.linspace(-hf.half_size[1], hf.half_size[1], nrow)
    X, Y = np.meshgrid(xs, ys)
    pts = np.stack([X, Y, hf.heights], axis=-1)[hf.hit]
    sel = np.random.default_rng(0).choice(len(pts), 400, replace=False)
    p_base = pts[sel] @ hf.T_base_patch[:3, :3].T + hf.T_base_patch[:3, 3]
    assert surface_distance(hull_cell.mesh_base, p_base).max() < 1e-6


def test_mujoco_hfield_layout_matches_samples(hull_cell) -> None:
    """A ray against MuJoCo's own hfield geom lands on the true surface."""
    cell = hull_cell
    m, d = cell.model, cell.data
    mujoco.mj_forward(m, d)
    gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "part")
    hf = cell.heightfield
    rng = np.random.default_rng(1)
    n = hf.T_base_patch[:3, 2]
    grid = TileGrid(hf)
    hits = []
    for u, v in rng.uniform(-0.3, 0.3, size=(40, 2)):
        o = hf.T_base_patch[:3, :3] @ np.array([u, v, 1.0]) + hf.T_base_patch[:3, 3]
        r, c = grid.cell_of(o)
        if not grid.valid[r, c]:
            continue  # a hole or beyond the part: the height field has a pit there
        geomid = np.zeros(1, np.int32)
        only_group0 = np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8)
        dist = mujoco.mj_ray(m, d, o, -n, only_group0, 1, -1, geomid)
        assert geomid[0] == gid
        hits.append(o - dist * n)
    assert len(hits) > 30
    # Piecewise-linear between samples 4 mm apart on a gently curved hull.
    assert surface_distance(cell.mesh_base, np.array(hits)).max() < 2e-5


def test_tiles_are_tangent_to_the_true_surface(hull_cell) -> None:
    grid = TileGrid(hull_cell.heightfield)
    p, n = surface_frame(hull_cell.mesh_base, hull_cell.heightfield.T_base_patch[:3, 3])
    r, c = grid.cell_of(p)
    from backend.core.transforms import matrix_from_quat_wxyz

    R = matrix_from_quat_wxyz(grid.quats[r, c])
    assert R[:, 2] @ n > np.cos(np.radians(0.1))
    top = grid.centers[r, c] + R[:, 2] * grid.half_extents[2]
    assert surface_distance(hull_cell.mesh_base, top[None])[0] < 1e-5


def test_patch_that_misses_the_part_is_an_error(hull_cell) -> None:
    from sim.physics import ContactPatch

    far = ContactPatch(np.array([50.0, 50.0, 50.0]), np.array([0.0, 0.0, 1.0]), (0.1, 0.1))
    with pytest.raises(PhysicsError, match="does not cover the part"):
        heightfield_from_mesh(hull_cell.mesh_base, far)


def test_protocols_are_implemented(hull_cell) -> None:
    robot = SimRobot(hull_cell)
    assert isinstance(robot, Robot)
    assert isinstance(robot.ft, ForceTorqueSensor)
    assert robot.control_period_s == pytest.approx(0.002)
