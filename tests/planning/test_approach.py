"""Approach: joint line, RRT-Connect around an obstacle, timing within limits (SPEC §5.5)."""

from __future__ import annotations

import fcl
import numpy as np
import pytest

from backend.planning import CollisionChecker, FclRobot, fcl_mesh
from backend.planning.approach import plan_approach
from backend.planning.geometry import frame_poses
from backend.planning.motion import interpolate, sample_trajectory, time_parameterize
from backend.robot import UR10E, load_tool_calibration
from tests.planning.conftest import HullCase


def test_straight_line_when_free(hull_case: HullCase) -> None:
    q0 = hull_case.capture.joint_positions
    q1 = q0 + np.array([0.5, 0.1, -0.2, 0.0, 0.3, 0.0])
    ap = plan_approach(CollisionChecker(hull_case.cloud.points), q0, q1)
    assert not ap.used_rrt
    assert ap.path.shape == (2, 6)


def test_rrt_goes_around_an_obstacle_on_the_line(hull_case: HullCase) -> None:
    q0 = hull_case.capture.joint_positions
    q1 = q0 + np.array([1.2, 0.0, 0.0, 0.0, 0.0, 0.0])  # swing the base: the wrist sweeps an arc
    mid = interpolate(q0, q1, 0.01)[len(interpolate(q0, q1, 0.01)) // 2]
    # the obstacle sits where the probe tip passes half way along the line
    cal = load_tool_calibration("cw_probe")
    wrist = (frame_poses(mid[None])[0, 7] @ cal.T_flange_tcp)[:3, 3]
    rng = np.random.default_rng(0)
    d = rng.normal(size=(4000, 3))
    ball = wrist + 0.10 * d / np.linalg.norm(
        d, axis=1, keepdims=True
    )  # a 0.2 m ball, surface points
    env = np.concatenate([hull_case.cloud.points, ball])
    ch = CollisionChecker(env)
    assert ch.free(np.stack([q0, q1])).all()
    ap = plan_approach(ch, q0, q1, rrt_time_s=10.0, seed=0)
    assert ap.used_rrt
    # ground truth: exact FCL at fine resolution against the ball and the seen scene
    env_truth = [fcl.CollisionObject(fcl.Sphere(0.10), fcl.Transform(wrist))]
    env_truth += [fcl_mesh(V, F) for V, F in hull_case.synthetic.visible_meshes()]
    robot = FclRobot()
    states = np.concatenate(
        [interpolate(ap.path[i], ap.path[i + 1], 0.005) for i in range(len(ap.path) - 1)]
    )
    for q in states:
        robot.set_configuration(q)
        assert not robot.collides(env_truth)
    dmin = np.inf
    for q in states[:: max(len(states) // 40, 1)]:
        robot.set_configuration(q)
        dmin = min(dmin, robot.min_distance(env_truth))
    print(
        f"RRT approach: {len(ap.path)} vertices, {ap.length_rad:.2f} rad, {ap.duration_s:.2f} s, "
        f"min clearance {1e3 * dmin:.1f} mm"
    )
    # and the obstacle really was on the straight line
    robot.set_configuration(mid)
    assert robot.min_distance(env_truth[:1]) < 0.0


@pytest.mark.parametrize("scale", [1.0, 0.5])
def test_time_parameterisation_respects_limits(scale: float) -> None:
    path = np.array(
        [[0, 0, 0, 0, 0, 0], [1.0, -0.5, 0.3, 2.0, 0, 0.1], [1.0, -0.5, 0.3, 2.0, 0.01, 0.1]]
    )
    t = time_parameterize(path, scale=scale)
    ts = np.linspace(0, t[-1], 4001)
    q = sample_trajectory(path, t, ts, scale=scale)
    v = np.diff(q, axis=0) / np.diff(ts)[:, None]
    a = np.diff(v, axis=0) / np.diff(ts)[1:, None]
    assert np.all(np.abs(v) <= scale * UR10E.v_max * 1.01)
    assert np.all(np.abs(a) <= scale * UR10E.a_max * 1.05)
    assert np.allclose(sample_trajectory(path, t, t, scale=scale), path)
    # the slowest joint (4: 2 rad at 180°/s, 300°/s², both scaled) sets the first
    # segment's time: its own fastest trapezoid d/v + v/a
    v4, a4 = scale * np.pi, scale * 300 * np.pi / 180
    assert t[1] == pytest.approx(2.0 / v4 + v4 / a4, rel=0.02)
