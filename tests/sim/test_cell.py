"""The MuJoCo scanning cell: protocols, press against the spring, lasers, couplant film, UT."""

from __future__ import annotations

import numpy as np
import pytest

from backend.control import TriggeredProbe
from backend.hardware import LaserArray, Robot, UltrasonicProbe
from backend.ndt import front_wall
from backend.robot import ik_tcp, nearest_solution
from sim.cell import SimCell, build_cell, reference_configuration
from sim.couplant import CouplantModel
from sim.faults import Faults, FaultyRobot
from sim.lasers import cast_lasers
from sim.physics.press import Q_REF


@pytest.fixture(scope="module")
def cell() -> SimCell:
    return build_cell("cfrp_plate", 0)


def _pose_over(cell: SimCell, depth_m: float, tilt_rad: float = 0.0) -> np.ndarray:
    """tcp pose over the plate's top at (-0.3, -0.1), ``depth_m`` below the surface,
    tilted about the part's x axis."""
    T_bp = cell.T_base_part
    p = T_bp[:3, :3] @ np.array([-0.3, -0.1, -depth_m]) + T_bp[:3, 3]
    c, s = np.cos(tilt_rad), np.sin(tilt_rad)
    R = np.array([[1, 0, 0], [0, -c, -s], [0, s, -c]])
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
    assert isinstance(cell.probe, TriggeredProbe)
    assert type(cell.robot).__name__ == "SimRobot"  # MuJoCo contact, not a stand-in
    assert Q_REF.shape == (6,)


@pytest.mark.parametrize("depth_mm", [-2.0, 1.0])
def test_held_press_follows_the_spring(cell: SimCell, depth_mm: float) -> None:
    """Arm moved to and held with the tcp ``depth_mm`` below the surface: the MuJoCo
    contact carries the spring force k·c."""
    T = _pose_over(cell, depth_mm * 1e-3)
    _put(cell, _pose_over(cell, -0.01))
    q = nearest_solution(ik_tcp(T, cell.tool).q[0], cell.robot.state().q)
    q0 = cell.robot.state().q
    for u in np.linspace(0.0, 1.0, 500):  # 1 s joint-space ramp, then hold 0.5 s
        cell.robot.command_joint_positions(q0 + u * (q - q0))
        s = cell.robot.sync()
    for _ in range(250):
        s = cell.robot.sync()
    truth = cell.contact()
    expected = 10.0 * (5.0 + depth_mm)  # tcp at the surface = 5 mm compression = 50 N
    assert truth.in_contact
    assert truth.normal_force_n == pytest.approx(expected, abs=1.0)
    assert -s.wrench_tcp[2] == pytest.approx(expected, abs=1.0)  # F/T: Fz < 0 pressing
    assert np.allclose(truth.normal_base, cell.T_base_part[:3, 2], atol=1e-3)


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


def test_couplant_film_follows_tilt_force_and_roughness() -> None:
    smooth = build_cell("cfrp_plate", 0, couplant=CouplantModel(roughness_rms_m=0.0))
    m = CouplantModel()
    flat = smooth.probe.film_at(_pose_over(smooth, 0.0))
    # Flat face on a flat plate: the gel layer everywhere.
    assert np.allclose(flat, m.gel_film_m, atol=1e-7)
    # Tilted by θ the face rests on an edge; the centre stands off by ½·w·tan θ.
    th = np.radians(1.5)
    tilted = smooth.probe.film_at(_pose_over(smooth, 0.0, tilt_rad=th))
    half_w = 0.5 * float(smooth.tool.probe_face_size[1])
    assert np.mean(tilted) - m.gel_film_m == pytest.approx(half_w * np.tan(th), rel=0.05)
    # More force squeezes the gel.
    f40 = smooth.probe.film_at(_pose_over(smooth, 0.0), force_n=40.0)
    f60 = smooth.probe.film_at(_pose_over(smooth, 0.0), force_n=60.0)
    assert np.mean(f40 - f60) == pytest.approx(20.0 * m.per_newton_m, rel=1e-6)
    # The roughness field has the configured RMS and zero mean.
    rough = build_cell("cfrp_plate", 0)
    assert rough.couplant is not None
    pts = np.random.default_rng(0).uniform(-0.3, 0.3, (20000, 3))
    r = rough.couplant.roughness_m(pts)
    assert np.std(r) == pytest.approx(m.roughness_rms_m, rel=0.15)
    assert abs(np.mean(r)) < 0.1 * m.roughness_rms_m


def test_triggered_shots_equal_synchronous_shots(cell: SimCell) -> None:
    _put(cell, _pose_over(cell, 0.0))
    for _ in range(100):
        cell.robot.sync()
    a = cell.probe.fire()
    cell.probe.trigger()
    cell.probe.trigger()
    assert cell.probe.pending == 2
    b = cell.probe.collect()
    assert len(b) == 2 and cell.probe.pending == 0
    fs = a.sample_rate_hz
    t = front_wall(np.stack([a.samples, *(x.samples for x in b)]), sample_rate_hz=fs)
    assert np.allclose(t.time_of_flight_s, t.time_of_flight_s[0], atol=2.0 / fs)
    assert np.allclose(b[0].T_base_tcp, a.T_base_tcp)


def test_force_spike_wraps_the_physics_robot() -> None:
    c = build_cell("cfrp_plate", 0, faults=Faults(force_spike=(0.01, 0.01, 100.0)))
    assert isinstance(c.robot, FaultyRobot)
    assert callable(c.robot.pose_fn("tcp"))  # the SimRobot's hooks stay reachable
    _put(c, _pose_over(c, -0.02))
    f = [-c.robot.sync().wrench_tcp[2] for _ in range(12)]
    assert min(f[5:9]) > 99.0 and abs(f[-1]) < 1.0 and abs(f[2]) < 1.0
