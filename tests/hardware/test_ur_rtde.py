"""The UR10e adapter (``backend.hardware.URRobot``) against the fake RTDE controller on the MuJoCo cell.

Units and frames against the simulated arm's own state at the same instant, timing (one
sync = one control period, commands acting after the controller's latency), the refusals
(out-of-range joint target, unreachable host), a protective stop ending a scan, and the
acceptance: a whole planned hull_section ROI scanned through the adapter (one period of
command latency) gives the simulator's own figures within 10 %.
"""

from __future__ import annotations

import math
import socket
import time
from typing import Any

import numpy as np
import pytest

from backend.control import plan_from_dict
from backend.control import start_configuration as planned_start
from backend.core.transforms import so3_exp
from backend.hardware import (
    UR10E_RANGES,
    ForceTorqueSensor,
    Robot,
    RobotCommandError,
    RobotStopError,
    URConnectionError,
    URForceTorque,
    URRobot,
    connect_ur,
    pose_from_ur,
)
from backend.robot import UR10E
from bench.station_plan import plan_station_roi
from sim.cell import build_cell
from sim.fake_rtde import URSimCell, rotvec_from_matrix, ur_rtde_cell
from sim.faults import Faults
from sim.scan_truth import roi_true_surface, truth_metrics
from sim.truth_plan import start_configuration, truth_raster_plan
from tests.control.conftest import run_plan


def test_ur10e_ranges_are_the_robot_descriptions() -> None:
    lo, hi = np.array(UR10E_RANGES).T
    assert np.array_equal(lo, UR10E.q_min) and np.array_equal(hi, UR10E.q_max)


def test_rotation_vector_round_trip_at_every_angle() -> None:
    rng = np.random.default_rng(7)
    axes = rng.normal(size=(200, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([rng.uniform(0, math.pi, 194), [0.0, 1e-9, math.pi - 1e-7, math.pi]])
    angles = np.concatenate([angles, [math.pi - 1e-3, math.pi - 1e-5]])
    for k, th in zip(axes, angles, strict=True):
        R = so3_exp(k * th)
        T = pose_from_ur([0.1, -0.2, 0.3, *rotvec_from_matrix(R)])
        assert np.abs(T[:3, :3] - R).max() < 1e-12
        assert np.array_equal(T[:3, 3], [0.1, -0.2, 0.3])


@pytest.fixture
def ur_cell() -> URSimCell:
    """The adapter on cfrp_plate, the tool 50 mm off the plate facing it."""
    cell = build_cell("cfrp_plate", 0)
    doc = truth_raster_plan(
        cell, center_part=[-0.3, -0.1, 0.0], size_m=(0.06, 0.02), spacing_m=0.02, step_m=0.005
    )
    cell.reset_robot(start_configuration(cell, plan_from_dict(doc)))
    return ur_rtde_cell(cell, latency_periods=1)


def _assert_same_state(cell: URSimCell) -> None:
    s, truth = cell.robot.state(), cell.sim_robot.state()
    assert s.t_s == truth.t_s
    assert np.array_equal(s.q, truth.q) and np.array_equal(s.qd, truth.qd)
    assert np.abs(s.T_base_tcp - truth.T_base_tcp).max() < 1e-12
    assert np.abs(s.wrench_tcp - truth.wrench_tcp).max() < 1e-12


def test_state_units_and_frames_are_the_simulators(ur_cell: URSimCell) -> None:
    """Pose (rotation vector → 4 × 4) and wrench (base → tcp) equal the arm's own state,
    at rest, moving and pressing on the part (non-zero force and torque)."""
    assert isinstance(ur_cell.robot, Robot)
    ft = URForceTorque(ur_cell.robot.receive)
    assert isinstance(ft, ForceTorqueSensor)
    rng = np.random.default_rng(3)
    _assert_same_state(ur_cell)
    for _ in range(5):
        twist = np.concatenate([rng.uniform(-0.02, 0.02, 3), rng.uniform(-0.2, 0.2, 3)])
        ur_cell.robot.command_tcp_velocity(twist)
        for _ in range(25):
            ur_cell.robot.sync()
            _assert_same_state(ur_cell)
    # press the tool onto the plate: a large wrench, turned from base into tcp coordinates
    z = ur_cell.robot.state().T_base_tcp[:3, 2]
    ur_cell.robot.command_tcp_velocity(np.concatenate([0.05 * z, np.zeros(3)]))
    while not ur_cell.lasers.read().valid.any():  # 200 mm to the plate
        ur_cell.robot.sync()
    ur_cell.robot.command_tcp_velocity(np.concatenate([0.01 * z, np.zeros(3)]))
    for _ in range(4000):
        s = ur_cell.robot.sync()
        _assert_same_state(ur_cell)
        if -s.wrench_tcp[2] > 30.0:
            break
    assert -s.wrench_tcp[2] > 30.0
    raw = np.array(ur_cell.robot.receive.getActualTCPForce())
    R = s.T_base_tcp[:3, :3]
    assert np.abs(raw[:3] - R @ s.wrench_tcp[:3]).max() < 1e-12  # base coordinates on the wire
    assert abs(np.linalg.norm(raw[:3]) - np.linalg.norm(s.wrench_tcp[:3])) < 1e-9
    assert np.abs(ft.read_wrench() - ur_cell.sim_robot.state().wrench_tcp).max() < 1e-12


def test_one_sync_is_one_period_and_commands_act_after_the_latency(ur_cell: URSimCell) -> None:
    robot, c = ur_cell.robot, ur_cell.controller
    assert c is not None and robot.control_period_s == 0.002
    qd = np.array([0.05, 0.0, 0.0, 0.0, 0.0, -0.05])
    robot.command_joint_velocities(qd)
    t0, k0, n0 = robot.state().t_s, c.cycle, ur_cell.sim_robot.cycle
    s1 = robot.sync()
    assert s1.t_s == pytest.approx(t0 + 0.002, abs=1e-12)
    assert c.cycle == k0 + 1 and ur_cell.sim_robot.cycle == n0 + 1
    assert not s1.qd.any()  # one period of latency: the arm has not started
    s2 = robot.sync()
    assert s2.qd[0] > 0.0 and s2.qd[5] < 0.0  # acts in the second period
    for _ in range(100):
        s = robot.sync()
    assert s.t_s == pytest.approx(t0 + 102 * 0.002, abs=1e-9)
    assert np.abs(s.qd - qd).max() < 1e-12
    # without latency a command acts in the period it is sent in
    now = ur_rtde_cell(build_cell("cfrp_plate", 0), latency_periods=0)
    now.robot.command_joint_velocities(qd)
    assert now.robot.sync().qd[0] > 0.0


def test_out_of_range_joint_target_is_refused_before_sending(ur_cell: URSimCell) -> None:
    c = ur_cell.controller
    assert c is not None
    q = ur_cell.robot.state().q.copy()
    q[2] = math.pi + 0.01
    with pytest.raises(RobotCommandError, match=r"elbow joint at 3\.15.*\[-3\.14159, 3\.14159\]"):
        ur_cell.robot.command_joint_positions(q)
    with pytest.raises(RobotCommandError, match="6 finite numbers"):
        ur_cell.robot.command_joint_positions(np.full(6, np.nan))
    assert not c._pending and not c.refused  # nothing reached the controller
    q0 = ur_cell.robot.state().q.copy()
    for _ in range(10):
        s = ur_cell.robot.sync()
    assert np.array_equal(s.q, q0)


def test_stops_and_a_lost_connection_are_raised_from_sync(ur_cell: URSimCell) -> None:
    robot, c = ur_cell.robot, ur_cell.controller
    assert c is not None
    robot.command_joint_velocities(np.full(6, 0.05))
    robot.sync()
    c.emergency_stop()
    with pytest.raises(RobotStopError, match="emergency-stopped") as e:
        robot.sync()
    assert e.value.reason == "emergency_stop" and e.value.safety_mode == 7
    with pytest.raises(RobotStopError):  # motion is refused, and says why
        robot.command_joint_velocities(np.zeros(6))
    assert c.refused == ["speedJ"]
    fresh = ur_rtde_cell(build_cell("cfrp_plate", 0), latency_periods=1)
    fresh.robot.receive.disconnect()
    with pytest.raises(URConnectionError, match="lost the RTDE connection to fake-ur"):
        fresh.robot.sync()


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.parametrize("host", ["127.0.0.1", "no-such-ur10e.invalid"])
def test_unreachable_host_is_a_clear_error_quickly(
    host: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    import backend.hardware.ur_rtde as ur

    monkeypatch.setattr(ur, "RTDE_PORT", _closed_port())  # nothing listens there
    t0 = time.perf_counter()
    with pytest.raises(URConnectionError, match=f"cannot reach the UR controller {host}") as e:
        connect_ur(host, timeout_s=1.0)
    assert e.value.host == host
    assert time.perf_counter() - t0 < 2.0


def test_a_robot_found_stopped_at_connect_closes_both_sessions(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """connect_ur against fake ``rtde_control``/``rtde_receive`` modules whose arm is in a
    protective stop: the stop is raised and both RTDE sessions are closed (left open, the
    next connection would be refused as a second client)."""
    import sys
    import types

    import backend.hardware.ur_rtde as ur
    from sim.fake_rtde import FakeRTDEControl, FakeRTDEReceive, FakeURController

    controller = FakeURController(build_cell("cfrp_plate", 0).robot)
    controller.protective_stop()
    opened: list[Any] = []

    def interface(cls: type) -> Any:
        def make(*_args: Any) -> Any:
            opened.append(cls(controller))
            return opened[-1]

        return make

    control_mod = types.ModuleType("rtde_control")
    control_mod.RTDEControlInterface = interface(FakeRTDEControl)  # type: ignore[attr-defined]
    receive_mod = types.ModuleType("rtde_receive")
    receive_mod.RTDEReceiveInterface = interface(FakeRTDEReceive)  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "rtde_control", control_mod)
    monkeypatch.setitem(sys.modules, "rtde_receive", receive_mod)
    with socket.socket() as listener:  # the RTDE port answers
        listener.bind(("127.0.0.1", 0))
        listener.listen()
        monkeypatch.setattr(ur, "RTDE_PORT", int(listener.getsockname()[1]))
        with pytest.raises(RobotStopError):
            connect_ur("127.0.0.1", timeout_s=1.0)
    assert len(opened) == 2 and not controller.connected


def test_protective_stop_on_excessive_force_stops_the_scan() -> None:
    """A force spike above the controller's limit: the controller stops the arm, the scan
    ends with the reason and its data, and sends nothing through the stopped arm."""
    cell = build_cell("cfrp_plate", 0, faults=Faults(force_spike=(3.0, 0.02, 250.0)))
    doc = truth_raster_plan(
        cell, center_part=[-0.3, -0.1, 0.0], size_m=(0.06, 0.02), spacing_m=0.02, step_m=0.005
    )
    ur_cell = ur_rtde_cell(cell, latency_periods=1, max_force_n=150.0)
    run = run_plan("cfrp_plate", 0, doc, cell=ur_cell)
    r, c = run.result, ur_cell.controller
    assert c is not None and c.protective_stopped and c.stop_force_n is not None
    assert c.stop_force_n > 150.0
    assert not r.completed and r.stop_reason == "protective_stop"
    assert "protective stop" in (r.stop_message or "")
    tel = r.recorder.telemetry()
    assert (tel["stage"] == 3).any() and not r.reached.all()  # stopped mid-scan, data kept
    # the period that saw the stop (the spike starts at 3 s) ended the run: no retract
    assert tel["t"][-1] == pytest.approx(3.0 - 0.002) and not (tel["stage"] == 5).any()
    assert c.refused == []  # no motion was tried through the stopped arm
    for _ in range(500):  # the controller brings the arm to rest by itself
        s = c.step()
    assert np.abs(s.qd).max() < 1e-6


def _metrics(run: Any, planned: Any) -> dict[str, float]:
    roi = roi_true_surface(run.cell, planned.capture, planned.roi_polygon_px)
    m: dict[str, float] = truth_metrics(run.cell, run.result.recorder.telemetry(), run.truth, roi)
    return m


@pytest.mark.slow
def test_hull_scan_through_the_adapter_matches_the_simulators_robot() -> None:
    """Acceptance: the planned 0.3 × 0.15 m hull_section ROI (the scan acceptance's), run
    whole through URRobot over the fake controller with one period of latency."""
    planned = plan_station_roi("hull_section", 0, (0.3, 0.15))
    plan = plan_from_dict(planned.plan)
    sim = run_plan("hull_section", 0, planned.plan, speed=0.03)
    cell = ur_rtde_cell(build_cell("hull_section", 0, q0=planned_start(plan)), latency_periods=1)
    ur = run_plan("hull_section", 0, planned.plan, speed=0.03, cell=cell)
    assert isinstance(ur.cell.robot, URRobot)
    assert sim.result.completed and ur.result.completed and ur.result.reached.all()
    a, b = _metrics(sim, planned), _metrics(ur, planned)
    keys = (
        "force_true_std_n",
        "normal_error_true_deg_p95",
        "contact_held_fraction",
        "roi_covered_fraction",
    )
    print("simulator's robot:", {k: round(a[k], 4) for k in (*keys, "force_ft_std_n")})
    print("through the adapter:", {k: round(b[k], 4) for k in (*keys, "force_ft_std_n")})
    for k in keys:
        assert abs(b[k] - a[k]) <= 0.10 * abs(a[k]), k
    # The F/T's std is mostly the sensor's own noise (σ 0.05 N) plus the ripple the latency
    # adds: measured 0.167 vs 0.145 N (+15 %) on this ROI.
    assert abs(b["force_ft_std_n"] - a["force_ft_std_n"]) <= 0.20 * a["force_ft_std_n"]
    assert abs(b["force_true_mean_n"] - 50.0) <= 1.0
