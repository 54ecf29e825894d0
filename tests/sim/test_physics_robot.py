"""SimRobot: Cartesian speed, limits, protective stop, position servo, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from backend.robot import UR10E
from sim.physics import PhysicsError, SimRobot, build_physics
from sim.physics.press import Q_REF, press_and_slide

Q_FREE = np.array([0.3, -1.4, 1.6, -1.8, -1.57, 0.2])


@pytest.fixture(scope="module")
def cell():
    return build_physics("cfrp_plate", 0)


def test_tcp_velocity_moves_at_commanded_speed(cell) -> None:
    robot = SimRobot(cell, q0=Q_FREE)
    twist = np.array([0.03, -0.02, 0.01, 0.0, 0.0, 0.0])
    p0 = robot.state().T_base_tcp[:3, 3].copy()
    R0 = robot.state().T_base_tcp[:3, :3].copy()
    robot.command_tcp_velocity(twist)
    for _ in range(100):  # ramp up under the acceleration limit
        robot.sync()
    p1 = robot.state().T_base_tcp[:3, 3].copy()
    n = 250
    for _ in range(n):
        state = robot.sync()
    v = (state.T_base_tcp[:3, 3] - p1) / (n * robot.control_period_s)
    assert np.linalg.norm(v - twist[:3]) < 0.01 * np.linalg.norm(twist[:3])
    # Orientation held (DLS damping leaves a small residual).
    dR = R0.T @ state.T_base_tcp[:3, :3]
    assert np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)) < np.radians(0.1)
    assert np.linalg.norm(state.T_base_tcp[:3, 3] - p0) > 0.01
    assert not robot.limit_flags.any


def test_joint_speed_and_acceleration_limits_are_enforced_and_flagged(cell) -> None:
    q0 = Q_REF.copy()
    q0[2] = -np.pi / 2  # room to speed up and brake before the elbow's +π
    robot = SimRobot(cell, q0=q0)
    robot.command_joint_velocities(np.full(6, 10.0))
    state = robot.sync()
    assert robot.limit_flags.acceleration
    assert np.all(np.abs(state.qd) <= UR10E.a_max * robot.control_period_s + 1e-12)
    for _ in range(400):
        state = robot.sync()
    assert robot.limit_flags.velocity
    assert np.all(np.abs(state.qd) <= UR10E.v_max + 1e-12)
    assert np.any(np.isclose(np.abs(state.qd), UR10E.v_max))  # scaled onto the limit
    assert robot.limit_events > 0
    qd_prev = state.qd
    robot.stop()
    for _ in range(600):
        state = robot.sync()
        assert np.all(np.abs(state.qd - qd_prev) <= UR10E.a_max * robot.control_period_s + 1e-9)
        qd_prev = state.qd
    assert np.allclose(state.qd, 0.0)


def test_joint_position_servo_reaches_target(cell) -> None:
    robot = SimRobot(cell, q0=Q_REF)
    target = Q_REF + np.array([0.2, -0.1, 0.15, 0.1, -0.2, 0.3])
    robot.command_joint_positions(target)
    for _ in range(1500):
        state = robot.sync()
    assert np.abs(state.q - target).max() < 1e-6
    assert np.allclose(state.qd, 0.0, atol=1e-6)


def test_joint_range_limit_stops_the_joint(cell) -> None:
    q0 = Q_REF.copy()
    q0[5] = 2 * np.pi - 0.001
    robot = SimRobot(cell, q0=q0)
    robot.command_joint_velocities(np.array([0, 0, 0, 0, 0, 1.0]))
    for _ in range(20):
        state = robot.sync()
    assert robot.limit_flags.position
    assert state.q[5] == pytest.approx(2 * np.pi)


def test_elbow_velocity_command_stops_at_its_range(cell) -> None:
    # the elbow's range is ±π (the upper arm blocks it beyond), the other joints ±2π
    q0 = Q_REF.copy()
    q0[2] = np.pi - 0.002
    robot = SimRobot(cell, q0=q0)
    robot.command_joint_velocities(np.array([0, 0, 1.0, 0, 0, 0]))
    flagged = False
    for _ in range(40):
        state = robot.sync()
        flagged |= robot.limit_flags.position
        assert state.q[2] <= np.pi
    assert flagged and state.q[2] == np.pi and state.qd[2] == 0.0
    # a twist that drives the elbow further keeps it there too
    robot.command_tcp_velocity(np.array([0.0, 0.0, 0.0, 0.0, 0.5, 0.0]))
    for _ in range(50):
        state = robot.sync()
        assert UR10E.q_min[2] <= state.q[2] <= UR10E.q_max[2]


@pytest.mark.parametrize(
    ("joint", "value"),
    [(2, np.pi + 1e-6), (2, -3.61), (0, 2 * np.pi + 0.01), (5, -7.0)],
)
def test_position_target_outside_the_range_is_refused(cell, joint: int, value: float) -> None:
    robot = SimRobot(cell, q0=Q_REF)
    target = Q_REF.copy()
    target[joint] = value
    name = UR10E.joint_names[joint]
    with pytest.raises(PhysicsError, match=rf"{name} at {value:.6g} rad, outside its range") as e:
        robot.command_joint_positions(target)
    assert e.value.field == name
    assert robot.state().q.tolist() == Q_REF.tolist()  # the arm still holds where it was
    with pytest.raises(PhysicsError, match=rf"configuration puts {name} at"):
        robot.reset(target)
    with pytest.raises(PhysicsError, match=rf"{name} at"):
        SimRobot(cell, q0=target)


def test_position_target_at_the_range_edge_is_accepted(cell) -> None:
    robot = SimRobot(cell, q0=Q_REF)
    target = np.array([0.0, -np.pi / 2, np.pi + 5e-10, -np.pi / 2, -np.pi / 2, 0.0])
    robot.command_joint_positions(target)  # rounding beyond the edge is clamped onto it
    robot.reset(np.array([2 * np.pi, -2 * np.pi, -np.pi, 0.0, 0.0, 2 * np.pi]))
    assert robot.state().q[2] == -np.pi


def test_bad_command_is_rejected(cell) -> None:
    robot = SimRobot(cell, q0=Q_REF)
    with pytest.raises(PhysicsError, match="6 finite numbers"):
        robot.command_joint_velocities(np.zeros(5))


def _run(cell, seed: int) -> np.ndarray:
    from sim.physics.press import configuration_for, surface_frame, tool_pose_over

    p, n = surface_frame(cell.mesh_base, cell.heightfield.T_base_patch[:3, 3])
    robot = SimRobot(cell, q0=configuration_for(tool_pose_over(p, n, 0.01), cell), seed=seed)
    log = press_and_slide(robot, duration_s=1.0, slide_m_s=0.03, slide_after_s=0.3)
    return np.column_stack([log.wrench_tcp, log.tcp_base])


def test_runs_are_bit_identical_for_a_seed(cell) -> None:
    a = _run(cell, 7)
    b = _run(cell, 7)
    assert np.array_equal(a, b)
    c = _run(cell, 8)
    assert not np.array_equal(a, c)  # the F/T noise differs


def test_sensor_hooks_follow_the_tcp(cell) -> None:
    robot = SimRobot(cell, q0=Q_FREE)
    pose = robot.pose_fn("tcp")
    seen: list[float] = []
    robot.add_sync_callback(lambda s: seen.append(s.t_s))
    robot.command_tcp_velocity(np.array([0.0, 0.0, 0.02, 0, 0, 0]))
    for _ in range(5):
        state = robot.sync()
    assert np.array_equal(pose(), state.T_base_tcp)
    assert seen == pytest.approx([0.002, 0.004, 0.006, 0.008, 0.010])
    with pytest.raises(PhysicsError, match="frame must be one of"):
        robot.pose_fn("elbow")  # type: ignore[arg-type]
