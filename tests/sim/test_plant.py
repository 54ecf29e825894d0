"""The plant models of the simulated cell: the ideal plant unchanged, each honest element
as specified (latency, timestamp jitter, encoder noise, F/T noise/bias/drift, mounts)."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from backend.control import ContactScanner, ScanConfig, plan_from_dict
from backend.core.transforms import invert_T
from backend.robot import load_tool_calibration
from sim.cell import build_cell
from sim.errors import SceneError
from sim.physics import SimRobot, build_physics
from sim.plant import HONEST, IDEAL, UNZEROED_BIAS, PlantModel, resolve_plant
from sim.truth_plan import start_configuration, truth_raster_plan

Q_FREE = np.array([0.3, -1.4, 1.6, -1.8, -1.57, 0.2])


def _short_scan(
    plant: PlantModel | str, seed: int = 0, periods: list[float] | None = None
) -> tuple[bool, int, str]:
    cell = build_cell("cfrp_plate", 0, seed=seed, plant=plant)
    if periods is not None:
        cell.sim_robot.add_sync_callback(lambda s: periods.append(s.t_s))
    doc = truth_raster_plan(
        cell, center_part=[-0.3, -0.1, 0.0], size_m=(0.04, 0.02), spacing_m=0.02
    )
    plan = plan_from_dict(doc)
    cell.reset_robot(start_configuration(cell, plan))
    r = ContactScanner(cell.robot, cell.lasers, cell.probe, config=ScanConfig(speed_m_s=0.03)).run(
        plan
    )
    tel = r.recorder.telemetry()
    h = hashlib.sha256()
    for k in sorted(tel):
        if k != "loop_compute_s":  # wall-clock compute time
            h.update(np.ascontiguousarray(tel[k]).tobytes())
    return bool(r.completed), len(r.recorder), h.hexdigest()[:16]


@pytest.fixture(scope="module")
def physics():
    return build_physics("cfrp_plate", 0)


def test_ideal_plant_is_exact_and_repeatable() -> None:
    """The ideal plant (the default): a seeded scan repeats bit for bit, its clock ticks
    exactly one period per sync (no jitter) and commands act at once (no latency)."""
    times: list[float] = []
    done, n, digest = _short_scan("ideal", periods=times)
    assert done and n > 1000
    assert _short_scan(PlantModel()) == (done, n, digest)
    dt = np.diff(np.asarray(times))
    assert np.ptp(dt) < 1e-12 and abs(float(dt.mean()) - 0.002) < 1e-12
    assert build_cell("cfrp_plate", 0).sim_robot.latency_periods == 0
    assert resolve_plant("ideal") is IDEAL == PlantModel()


def test_honest_plant_scan_is_seeded_and_differs() -> None:
    a, b = _short_scan("honest", seed=3), _short_scan(HONEST, seed=3)
    assert a == b and a[0]
    assert a[2] != _short_scan("honest", seed=4)[2] != _short_scan("ideal", seed=3)[2]


def test_commands_act_after_the_latency(physics) -> None:
    twist = np.array([0.02, 0.0, 0.0, 0.0, 0.0, 0.0])
    runs = {}
    for lat in (0, 2):
        robot = SimRobot(physics, q0=Q_FREE, latency_periods=lat)
        qs = [robot.state().q]
        robot.command_tcp_velocity(twist)
        for _ in range(20):
            qs.append(robot.sync().q)
        runs[lat] = np.array(qs)
    # Two periods standing still, then exactly the undelayed motion two periods late.
    assert np.array_equal(runs[2][:3], np.repeat(runs[0][:1], 3, axis=0))
    np.testing.assert_array_equal(runs[2][2:], runs[0][:-2])
    assert HONEST.latency_periods == (1, 3)
    assert {HONEST.draw_latency(s) for s in range(40)} == {1, 2, 3}


def test_timestamps_jitter_and_encoders_are_noisy(physics) -> None:
    robot = SimRobot(physics, q0=Q_FREE, timestamp_jitter_s=200e-6, encoder_sigma_rad=1e-5)
    states = [robot.sync() for _ in range(4000)]
    t = np.array([s.t_s for s in states])
    dt = np.diff(t)
    assert np.all(dt > 0.0)
    assert abs(dt.mean() - 0.002) < 2e-6
    assert 180e-6 < dt.std() < 220e-6
    # The arm holds still: the reported q scatter about the true one by the encoder σ.
    dq = np.array([s.q for s in states]) - robot._q
    assert 0.95e-5 < dq.std() < 1.05e-5 and abs(dq.mean()) < 1e-6
    dp = np.array([s.T_base_tcp[:3, 3] for s in states]) - physics.T_base_tcp()[:3, 3]
    assert 1e-6 < np.linalg.norm(dp, axis=1).mean() < 1e-4


def test_ft_noise_bias_and_drift(physics) -> None:
    """Free space: the reading is noise + bias + drift; each has its specified size."""
    robot = SimRobot(physics, q0=Q_FREE, ft_noise=(0.0, 0.0), ft_drift=(0.05, 0.005))
    w = np.array([robot.sync().wrench_tcp for _ in range(5000)])
    steps = np.diff(w, axis=0)
    assert 0.95 < steps[:, :3].std() / (0.05 * np.sqrt(0.002)) < 1.05
    assert 0.95 < steps[:, 3:].std() / (0.005 * np.sqrt(0.002)) < 1.05
    noisy = SimRobot(physics, q0=Q_FREE, ft_noise=(HONEST.ft_sigma_force_n, 0.2 / 3))
    w = np.array([noisy.sync().wrench_tcp for _ in range(3000)])
    assert abs(w[:, :3].std() / (5.0 / 3) - 1) < 0.03
    biases = np.array(
        [
            SimRobot(physics, q0=Q_FREE, ft_bias=UNZEROED_BIAS, plant_seed=s).ft.bias
            for s in range(60)
        ]
    )
    assert abs(biases[:, :3].std() / UNZEROED_BIAS[0] - 1) < 0.15
    assert HONEST.ft_bias_force_n == 0.0  # zeroed before contact: drift only


def test_true_mounts_off_nominal_backend_keeps_nominal() -> None:
    cell = build_cell("cfrp_plate", 0, plant="honest", seed=5)
    nominal = load_tool_calibration("cw_probe")
    assert np.array_equal(cell.tool.T_flange_laser, nominal.T_flange_laser)
    true = cell.true_tool
    assert true is not None
    assert np.array_equal(true.T_flange_tcp, nominal.T_flange_tcp)
    for T_true, T_nom in zip(true.T_flange_laser, nominal.T_flange_laser, strict=True):
        d = invert_T(T_nom) @ T_true
        angle = np.arccos(np.clip((np.trace(d[:3, :3]) - 1) / 2, -1, 1))
        assert abs(angle - HONEST.laser_mount_rad) < 1e-9
        offset = np.linalg.norm(T_true[:3, 3] - T_nom[:3, 3])
        assert 1e-4 < offset <= HONEST.laser_mount_m + HONEST.tcp_m + 1e-12
    ideal = build_cell("cfrp_plate", 0, plant="ideal")
    assert ideal.true_tool is ideal.tool


def test_bad_plants_are_refused() -> None:
    with pytest.raises(SceneError):
        resolve_plant("perfect")
    with pytest.raises(SceneError):
        PlantModel(latency_periods=(3, 1))
    with pytest.raises(SceneError):
        PlantModel(encoder_sigma_rad=-1.0)
    assert HONEST.capture_errors().mount_m == 0.001
