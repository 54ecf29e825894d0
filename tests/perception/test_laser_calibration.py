"""Laser-mount and tcp calibration against the simulator's true mounts.

The simulated HG-C1030 beams sit on seeded true mounts 2 mm and 0.7° off the nominal
calibration (the tcp 2 mm along its axis); the robot shows them the CFRP plate at 15–35°
tilts planned on the nominal calibration; the readings are the simulator's ray casts with
the sensor's noise (σ 10 µm).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from backend.core.transforms import so3_log
from backend.perception.handeye import CalibrationError, write_tool_calibration
from backend.perception.laser_calibration import (
    LaserPlaneView,
    calibrate_lasers,
    calibrate_tcp,
)
from backend.robot import ToolCalibration, load_tool_calibration
from sim.lasers import (
    cast_lasers,
    flush_contact_poses,
    laser_plane_poses,
    surface_point,
    true_laser_tool,
)
from sim.scene import load_scene
from sim.world import World, build_world

STATION = 0
PLANE_POINT_PART = np.array([-0.3, -0.2, 0.0])


def readings(
    world: World, truth: ToolCalibration, T_bf: np.ndarray, seed: int
) -> list[LaserPlaneView]:
    rng = np.random.default_rng(seed)
    T_cell_base = world.T_cell_base[STATION]
    out = []
    for T in T_bf:
        r = cast_lasers(
            world, T_cell_base @ T, truth.T_flange_laser, truth.T_flange_tcp, rng,
            range_m=truth.laser_range, tolerance_m=truth.laser_range_tolerance,
            accuracy_m=truth.laser_accuracy,
        )  # fmt: skip
        out.append(LaserPlaneView(T, r.distances_m))
    return out


@pytest.fixture(scope="module")
def world() -> World:
    return build_world(load_scene("cfrp_plate"))


@pytest.mark.parametrize("seed", [0, 4, 6])
def test_recovers_true_laser_and_tcp_mounts(world: World, seed: int, tmp_path: Path) -> None:
    nominal = load_tool_calibration("cw_probe")
    truth = true_laser_tool(nominal, np.random.default_rng(seed))
    p, n = surface_point(world, STATION, PLANE_POINT_PART)
    T_bf = laser_plane_poses(nominal, p, n, np.random.default_rng(seed + 50), per_laser=100)
    cal = calibrate_lasers(readings(world, truth, T_bf, seed), nominal.T_flange_laser)

    do = np.linalg.norm(cal.T_flange_laser[:, :3, 3] - truth.T_flange_laser[:, :3, 3], axis=1)
    dd = np.degrees(np.arccos(np.clip(
        np.einsum("ij,ij->i", cal.T_flange_laser[:, :3, 2], truth.T_flange_laser[:, :3, 2]), -1, 1
    )))  # fmt: skip
    d0 = np.linalg.norm(nominal.T_flange_laser[:, :3, 3] - truth.T_flange_laser[:, :3, 3], axis=1)
    print(
        f"seed {seed}: origins {do * 1e3} mm, directions {dd} deg, plane rms "
        f"{cal.residual_rms_m * 1e6:.1f} um (nominal {cal.nominal_rms_m * 1e3:.3f} mm), "
        f"sd {cal.origin_sd_m * 1e3} mm"
    )
    assert np.allclose(d0, 0.002)
    # the beam where it measures (mid-window) and its origin, 30 mm behind the window
    w, w_true = (
        T[:, :3, 3] + truth.laser_range * T[:, :3, 2]
        for T in (cal.T_flange_laser, truth.T_flange_laser)
    )
    dw = np.linalg.norm(w - w_true, axis=1)
    print(f"working points {dw * 1e3} mm")
    assert do.max() < 0.12e-3  # acceptance 0.2 mm; measured ≤ 0.089 mm
    assert dw.max() < 0.03e-3  # measured ≤ 0.021 mm
    assert dd.max() < 0.2  # measured ≤ 0.15°
    assert abs(np.degrees(np.arccos(abs(cal.n_base @ n)))) < 0.01
    assert cal.residual_rms_m < 1.5 * truth.laser_accuracy

    contacts = flush_contact_poses(truth, p, n, np.random.default_rng(seed + 90))
    tcp = calibrate_tcp(contacts, cal.n_base, cal.c_m, nominal.T_flange_tcp)
    dt = np.linalg.norm(tcp.T_flange_tcp[:3, 3] - truth.T_flange_tcp[:3, 3])
    dz = np.degrees(
        np.linalg.norm(so3_log(tcp.T_flange_tcp[:3, :3].T @ truth.T_flange_tcp[:3, :3]))
    )
    print(f"tcp {dt * 1e3:.4f} mm, {dz:.4f} deg")
    assert dt < 0.03e-3  # measured ≤ 0.018 mm
    assert dz < 0.01

    out = write_tool_calibration(
        "cw_probe", tmp_path / "tool.yaml", T_flange_laser=cal.T_flange_laser,
        T_flange_tcp=tcp.T_flange_tcp,
    )  # fmt: skip
    loaded = load_tool_calibration(out)
    np.testing.assert_allclose(loaded.T_flange_laser, cal.T_flange_laser, atol=1e-9)
    np.testing.assert_allclose(loaded.T_flange_tcp, tcp.T_flange_tcp, atol=1e-9)
    np.testing.assert_allclose(loaded.T_flange_camera, nominal.T_flange_camera, atol=1e-12)


def test_too_few_poses(world: World) -> None:
    nominal = load_tool_calibration("cw_probe")
    truth = true_laser_tool(nominal, np.random.default_rng(1))
    p, n = surface_point(world, STATION, PLANE_POINT_PART)
    T_bf = laser_plane_poses(nominal, p, n, np.random.default_rng(2), per_laser=3)
    with pytest.raises(CalibrationError, match="too few poses: each laser needs at least 6"):
        calibrate_lasers(readings(world, truth, T_bf, 1), nominal.T_flange_laser)


def test_untilted_poses_are_degenerate(world: World, tmp_path: Path) -> None:
    nominal = load_tool_calibration("cw_probe")
    truth = true_laser_tool(nominal, np.random.default_rng(3))
    p, n = surface_point(world, STATION, PLANE_POINT_PART)
    # a few degrees of tilt only: every beam reads, but its origin along the beam is free
    T_bf = laser_plane_poses(
        nominal, p, n, np.random.default_rng(4), per_laser=30, tilt_deg=(0.0, 3.0),
        clearance_m=-0.01,
    )  # fmt: skip
    with pytest.raises(CalibrationError, match="degenerate poses: they leave laser"):
        calibrate_lasers(readings(world, truth, T_bf, 3), nominal.T_flange_laser)
    assert not list(tmp_path.iterdir())


def test_too_few_contacts() -> None:
    nominal = load_tool_calibration("cw_probe")
    with pytest.raises(CalibrationError, match="at least 3 contacts; got 2"):
        calibrate_tcp(np.stack([np.eye(4)] * 2), np.array([0, 0, 1.0]), 0.0, nominal.T_flange_tcp)


def test_sim_lasers_cast_true_mounts_report_nominal_points(world: World) -> None:
    from backend.core.transforms import invert_T
    from sim.lasers import SimLaserArray

    nominal = load_tool_calibration("cw_probe")
    truth = true_laser_tool(nominal, np.random.default_rng(5))
    p, n = surface_point(world, STATION, PLANE_POINT_PART)
    T = flush_contact_poses(nominal, p, n, np.random.default_rng(6), count=1)[0]
    T[:3, 3] += 0.001 * n
    arr = SimLaserArray(world, STATION, truth, lambda: T, np.random.default_rng(0), nominal=nominal)
    got = arr.read()
    # true range: the true beam to the plane n·x = n·p
    o = T[:3, :3] @ truth.T_flange_laser[:, :3, 3].T + T[:3, 3:4]
    d = T[:3, :3] @ truth.T_flange_laser[:, :3, 2].T
    t_true = (n @ p - n @ o) / (n @ d)
    np.testing.assert_allclose(got.distances_m, t_true, atol=6 * truth.laser_accuracy)
    T_tcp_laser = invert_T(nominal.T_flange_tcp)[None] @ nominal.T_flange_laser
    expect = T_tcp_laser[:, :3, 3] + T_tcp_laser[:, :3, 2] * got.distances_m[:, None]
    np.testing.assert_allclose(got.points_tcp, expect, atol=1e-12)
