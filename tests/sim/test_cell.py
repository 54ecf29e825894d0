"""The quasi-static scanning cell against its contact law and the shared laser model."""

from __future__ import annotations

import numpy as np
import pytest

from backend.hardware import LaserArray, Robot, UltrasonicProbe
from backend.robot import ik_tcp, nearest_solution
from sim.cell import Q_REF, SimCell, build_cell, reference_configuration
from sim.lasers import cast_lasers


@pytest.fixture(scope="module")
def cell() -> SimCell:
    return build_cell("cfrp_plate", 0)


def _pose_over(cell: SimCell, depth_m: float, tilt_rad: float = 0.0) -> np.ndarray:
    """tcp pose over the plate's top at (-0.3, -0.1) pressed ``depth_m`` below the surface."""
    T_bp = cell.T_base_part
    p = T_bp[:3, :3] @ np.array([-0.3, -0.1, depth_m * -1.0]) + T_bp[:3, 3]
    c, s = np.cos(tilt_rad), np.sin(tilt_rad)
    R = np.array([[1, 0, 0], [0, -c, -s], [0, s, -c]]) @ np.diag([1.0, 1.0, 1.0])
    T = np.eye(4)
    T[:3, :3] = T_bp[:3, :3] @ R
    T[:3, 3] = p
    return T


def _put(cell: SimCell, T: np.ndarray) -> None:
    q = nearest_solution(ik_tcp(T, cell.tool).q[0], reference_configuration(T[:3, 3]))
    cell.reset_robot(q)


def test_cell_implements_the_protocols(cell: SimCell) -> None:
    assert isinstance(cell.robot, Robot)
    assert isinstance(cell.lasers, LaserArray)
    assert isinstance(cell.probe, UltrasonicProbe)
    assert Q_REF.shape == (6,)


@pytest.mark.parametrize("depth_mm", [-2.0, 0.0, 1.0, 3.0])
def test_spring_force_follows_hooke(cell: SimCell, depth_mm: float) -> None:
    _put(cell, _pose_over(cell, depth_mm * 1e-3))
    s = cell.robot.state()
    truth = cell.contact()
    # tcp at the surface = nominal 5 mm compression = 50 N; k = 10 N/mm.
    expected = max(0.0, 10.0 * (5.0 + depth_mm))
    assert truth.normal_force_n == pytest.approx(expected, abs=0.2)
    assert -s.wrench_tcp[2] == pytest.approx(expected, abs=0.3)  # F/T, Fz < 0 when pressing
    if expected > 0:
        assert np.allclose(truth.normal_base, cell.T_base_part[:3, 2], atol=1e-6)


def test_lasers_match_the_shared_laser_model(cell: SimCell) -> None:
    _put(cell, _pose_over(cell, 0.0, tilt_rad=0.05))
    r = cell.lasers.read()
    T_flange = cell.robot.state().T_base_tcp @ np.linalg.inv(cell.tool.T_flange_tcp)
    ref = cast_lasers(
        cell.world,
        cell.world.T_cell_base[cell.station] @ T_flange,
        cell.tool.T_flange_laser,
        cell.tool.T_flange_tcp,
        np.random.default_rng(1),
        accuracy_m=1e-12,
    )
    assert r.valid.all()
    assert np.allclose(r.distances_m, ref.distances_m, atol=1e-4)
    assert np.allclose(r.points_tcp, ref.points_tcp, atol=1e-4)


def test_friction_opposes_sliding(cell: SimCell) -> None:
    _put(cell, _pose_over(cell, 0.0))
    v = np.array([0.03, 0.0, 0.0, 0.0, 0.0, 0.0])
    cell.robot.command_tcp_velocity(v)
    for _ in range(100):
        s = cell.robot.sync()
    F_base = s.T_base_tcp[:3, :3] @ s.wrench_tcp[:3]
    ft = F_base - (F_base @ cell.T_base_part[:3, 2]) * cell.T_base_part[:3, 2]
    assert ft[0] < 0.0
    assert np.linalg.norm(ft) / cell.contact().normal_force_n == pytest.approx(0.25, abs=0.02)
