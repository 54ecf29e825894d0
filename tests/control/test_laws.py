"""Control laws against closed-form ground truth (thesis Eqs. 4.2-4.4)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from backend.control import (
    ForceGains,
    LoopTimer,
    PIState,
    SafetyLimits,
    check_limits,
    compliant_velocity,
    damped_angular_velocity,
    dominant_axis,
    laser_plane_normal_tcp,
    minimal_rotation,
    orientation_error,
    pi_force_step,
    project_tangent,
    surface_rotation,
    tangent_velocity,
    waypoint_reached,
)
from backend.control.orientation import normal_correction
from backend.core.transforms import so3_exp
from backend.robot import UR10E

vec3 = st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).map(np.array)


def _laser_points_on_plane(n_tcp: np.ndarray, offset: float) -> np.ndarray:
    """Hits of three beams along tcp z at 40 mm radius on the plane n·p = offset."""
    ang = np.deg2rad([270.0, 30.0, 150.0])
    xy = 0.04 * np.column_stack([np.cos(ang), np.sin(ang)])
    z = (offset - xy @ n_tcp[:2]) / n_tcp[2]
    return np.column_stack([xy, z])


@settings(max_examples=50, deadline=None)
@given(vec3, st.floats(-0.003, 0.003))
def test_laser_plane_recovers_a_tilted_plane(w: np.ndarray, offset: float) -> None:
    tilt = 0.3 * w  # up to ~30 deg
    n_true = so3_exp(tilt) @ np.array([0.0, 0.0, -1.0])
    pts = _laser_points_on_plane(n_true, offset * n_true[2])
    n = laser_plane_normal_tcp(pts)
    assert n is not None
    assert np.allclose(n, n_true, atol=1e-9)


def test_laser_plane_needs_three_returns() -> None:
    pts = _laser_points_on_plane(np.array([0.0, 0.0, -1.0]), 0.0)
    pts[1] = np.nan
    assert laser_plane_normal_tcp(pts) is None


@settings(max_examples=50, deadline=None)
@given(vec3, vec3)
def test_correction_turns_tool_z_onto_the_normal(w_tool: np.ndarray, w_tilt: np.ndarray) -> None:
    R_r = so3_exp(2.0 * w_tool)
    n_tcp = so3_exp(0.4 * w_tilt) @ np.array([0.0, 0.0, -1.0])
    R_s = surface_rotation(R_r, n_tcp)
    # R_s's z is the inward normal in the base frame and R_s is a rotation.
    assert np.allclose(R_s[:, 2], -(R_r @ n_tcp), atol=1e-9)
    assert np.allclose(R_s.T @ R_s, np.eye(3), atol=1e-9)
    omega = orientation_error(R_s, R_r)
    assert np.allclose(so3_exp(omega) @ R_r, R_s, atol=1e-9)
    # The closed form used in the loop equals log(R_s R_rᵀ).
    assert np.allclose(normal_correction(R_r, n_tcp), omega, atol=1e-9)
    # Least rotation: ω is perpendicular to tool z and has the tilt angle.
    assert abs(omega @ R_r[:, 2]) < 1e-9
    c = np.cross(R_r[:, 2], R_s[:, 2])
    ang = np.arctan2(np.linalg.norm(c), R_r[:, 2] @ R_s[:, 2])
    assert np.linalg.norm(omega) == pytest.approx(ang, abs=1e-9)


def test_minimal_rotation_antiparallel() -> None:
    R = minimal_rotation([0.0, 0.0, 1.0], [0.0, 0.0, -1.0])
    assert np.allclose(R @ [0.0, 0.0, 1.0], [0.0, 0.0, -1.0])


def test_damped_rate_is_half_the_error_per_mean_plus_std_loop() -> None:
    w = np.array([0.0, 0.01, 0.0])
    rate = damped_angular_velocity(w, 0.002, 0.0005, max_rate_rad_s=10.0)
    assert np.allclose(rate, 0.5 * w / 0.0025)
    clipped = damped_angular_velocity(np.array([0.0, 1.0, 0.0]), 0.002, 0.0, max_rate_rad_s=1.0)
    assert np.linalg.norm(clipped) == pytest.approx(1.0)


def test_loop_timer_mean_and_std() -> None:
    t = LoopTimer(0.002)
    assert t.mean_s == 0.002 and t.std_s == 0.0
    xs = [0.002, 0.003, 0.001, 0.004]
    for x in xs:
        t.add(x)
    t.add(-1.0)
    assert t.mean_s == pytest.approx(np.mean(xs))
    assert t.std_s == pytest.approx(np.std(xs, ddof=1))


def test_pi_converges_on_a_spring() -> None:
    """PI on an ideal 10 kN/m spring reaches 50 N without steady-state error."""
    k, dt, x = 1e4, 0.002, 0.0
    state = PIState()
    g = ForceGains()
    f = 0.0
    for _ in range(2000):
        v, state = pi_force_step(f, state, dt, g)
        x += v * dt
        f = k * max(x, 0.0) + 3.0  # a constant disturbance the integral must remove
    assert f == pytest.approx(50.0, abs=0.05)
    v, _ = pi_force_step(200.0, PIState(), dt, g)
    assert v == -g.max_speed_m_s  # clipped, and pulls back when over-pressed


def test_compliance_only_along_the_dominant_axis() -> None:
    z = np.array([0.3, -0.9, 0.3])
    z /= np.linalg.norm(z)
    assert dominant_axis(z) == 1
    v = compliant_velocity(0.01, z)
    assert v[0] == 0.0 and v[2] == 0.0
    assert v @ z == pytest.approx(0.01)


def test_tangent_velocity_projects_and_slows_down() -> None:
    R = so3_exp(np.array([0.2, -0.1, 0.3]))
    p = np.array([0.1, 0.2, 0.3])
    delta = 0.05 * R[:, 0] + 0.02 * R[:, 1] + 0.01 * R[:, 2]  # 10 mm error along the normal
    dp = project_tangent(delta, R)
    assert np.allclose(dp, 0.05 * R[:, 0] + 0.02 * R[:, 1])
    step = tangent_velocity(p, p + delta, R, speed_m_s=0.03, loop_mean_s=0.002)
    assert np.linalg.norm(step.velocity) == pytest.approx(0.03)
    assert step.velocity @ R[:, 2] == pytest.approx(0.0, abs=1e-12)
    assert step.distance_m == pytest.approx(np.hypot(0.05, 0.02))
    near = tangent_velocity(p, p + 2e-5 * R[:, 0], R, speed_m_s=0.03, loop_mean_s=0.002)
    assert np.linalg.norm(near.velocity) == pytest.approx(2e-5 / 0.002)  # one loop's worth


def test_waypoint_reached() -> None:
    assert waypoint_reached(0.0005, 0.0005, 0.001)
    assert not waypoint_reached(0.002, 0.002, 0.001)
    assert waypoint_reached(0.002, -0.0001, 0.001)  # passed it


def test_safety_limits() -> None:
    lim = SafetyLimits()
    q = np.zeros(6)
    ok = dict(q=q, qd=np.zeros(6), tcp_speed_m_s=0.03, lost_for_s=0.0, limits=lim)
    assert check_limits(force_n=50.0, **ok) is None
    hit = check_limits(force_n=151.0, **ok)
    assert hit is not None and hit[0] == "over_force" and "150" in hit[1]
    hit = check_limits(force_n=0.0, **{**ok, "lost_for_s": 0.6})
    assert hit is not None and hit[0] == "contact_lost"
    hit = check_limits(force_n=50.0, **{**ok, "q": UR10E.q_max - 0.01})
    assert hit is not None and hit[0] == "joint_limit"
    hit = check_limits(force_n=50.0, **{**ok, "qd": UR10E.v_max})
    assert hit is not None and hit[0] == "speed_limit"
    hit = check_limits(force_n=50.0, **{**ok, "tcp_speed_m_s": 1.0})
    assert hit is not None and hit[0] == "speed_limit"


def test_plan_parsing_accepts_the_planner_format_and_rejects_bad_input() -> None:
    from backend.control import PlanFormatError, plan_from_dict

    q0 = [0.1, -1.0, 1.0, -1.0, -1.5, 0.0]
    doc = {
        "waypoints": [
            {"p": [0.5, 0.0, 0.1], "n": [0.0, 0.0, 2.0], "segment": 0},
            {"p": [0.52, 0.0, 0.1], "n": [0.0, 0.0, 1.0], "segment": 0},
        ],
        "joint_path": [q0, q0],
        "approach": {"path": [[0.0] * 6, q0], "times": [0.0, 1.0]},
    }
    plan = plan_from_dict(doc)
    assert len(plan) == 2 and np.allclose(plan.normals_base[0], [0, 0, 1])
    assert plan.approach.shape == (1, 6)  # the on-surface start configuration is dropped
    assert plan.path_length_m() == pytest.approx(0.02)
    with pytest.raises(PlanFormatError, match="waypoints"):
        plan_from_dict({"tool_poses": []})
    with pytest.raises(PlanFormatError, match="non-zero"):
        plan_from_dict({"waypoints": [{"p": [0, 0, 0], "n": [0, 0, 0]}]})
    with pytest.raises(PlanFormatError, match="tool_poses"):
        plan_from_dict({**doc, "tool_poses": [np.eye(4).tolist()]})


def test_laser_plane_filter_rejects_jumps_and_confirms_real_changes() -> None:
    from backend.control.laser_filter import LaserPlaneFilter

    def n(deg: float) -> np.ndarray:
        a = np.radians(deg)
        return np.array([np.sin(a), 0.0, np.cos(a)])

    f = LaserPlaneFilter(np.radians(1.0), confirm=3)
    assert f.accept(n(0.0))
    assert all(f.accept(n(0.01 * k)) for k in range(1, 50))  # a slowly turning surface
    assert not f.accept(n(5.0))  # one beam on a hole's rim
    assert f.accept(n(0.5))  # back on the surface: still consistent with the last
    assert not f.accept(n(6.0)) and not f.accept(n(6.1))
    assert f.accept(n(6.2))  # three agreeing readings: a real change
    assert f.accept(n(6.3))
    f.reset()
    assert f.accept(n(40.0))
