"""Station captures: collision-free configurations within the joint ranges (exact FCL truth),
reached from the station's home along a checked joint path."""

from __future__ import annotations

from pathlib import Path

import fcl
import numpy as np
import pytest

from backend.planning import CollisionChecker, FclRobot
from backend.planning.geometry import frame_poses
from backend.robot import UR10E, fk, load_tool_calibration
from sim.capture import capture_station, collision_environment
from sim.capture_path import free_home, home_configuration, joint_path_to
from sim.configuration_check import ConfigurationCheck, interpolate_joint_path, station_check
from sim.scene import load_scene
from sim.station_pose import (
    default_target,
    elbow_up,
    reachable_camera_pose,
    station_configuration,
)
from sim.world import build_world

SCENES = sorted(p.stem for p in (Path(__file__).parents[2] / "sim" / "scenes").glob("*.yaml"))


def fcl_collisions(q: np.ndarray, env: list) -> list[str]:  # type: ignore[type-arg]
    """Names of the bodies in contact (FCL, zero margin) with the scene or each other."""
    robot = FclRobot()
    robot.set_configuration(q)
    objs, prims = robot.objects, robot.model.primitives
    req = fcl.CollisionRequest()
    hits = []
    for a, b in robot.model.self_pairs:
        if fcl.collide(objs[a], objs[b], req, fcl.CollisionResult()):
            hits.append(f"{prims[a].name}/{prims[b].name}")
    for o, p in zip(objs, prims, strict=True):
        if p.frame == 0:
            continue
        if any(fcl.collide(o, e, req, fcl.CollisionResult()) for e in env):
            hits.append(p.name)
    return hits


@pytest.mark.parametrize("scene", SCENES)
def test_default_capture_of_every_station_is_collision_free(scene: str) -> None:
    world = build_world(load_scene(scene))
    for k in range(len(world.scene.stations)):
        env = collision_environment(world, k)
        _, _, q = station_configuration(world, k)
        hits = fcl_collisions(q, env)
        print(scene, k, np.round(q, 3), "elbow up" if elbow_up(q)[0] else "elbow down", hits)
        assert hits == [], f"{scene} station {k}: {hits}"


def test_hull_section_capture_passes_the_planners_own_check() -> None:
    # the planner's checker (self-collision, conservative) accepts the capture pose
    world = build_world(load_scene("hull_section"))
    _, _, q = station_configuration(world, 0, distance=1.0)
    far = np.array([[10.0, 10.0, 10.0]])
    assert CollisionChecker(far).free(q[None])[0]


def test_pose_search_skips_colliding_branches() -> None:
    # An obstacle filling the space of the first choice forces another branch or view.
    world = build_world(load_scene("hull_section"))
    cal = load_tool_calibration("cw_probe")
    target, normal = default_target(world, 0)
    _, T_flange_any, q_any = reachable_camera_pose(target, normal, 1.0, cal.T_flange_camera)
    block = fcl.CollisionObject(fcl.Box(0.2, 0.2, 0.2), fcl.Transform(T_flange_any[:3, 3]))
    env = [*collision_environment(world, 0), block]
    free = ConfigurationCheck(env)
    _, _, q_free = reachable_camera_pose(target, normal, 1.0, cal.T_flange_camera, check=free)
    assert free.free(q_free) and not free.free(q_any)
    assert fcl_collisions(q_free, env) == []
    # without the check the preferred branch is taken whatever it hits
    hits = fcl_collisions(q_any, env)
    print("unchecked:", np.round(q_any, 3), hits)
    assert hits and not np.allclose(q_any, q_free)


def _inside(q: np.ndarray) -> bool:
    return bool(np.all((q >= UR10E.q_min) & (q <= UR10E.q_max)))


@pytest.mark.parametrize("scene", SCENES)
def test_every_station_capture_is_in_range_and_reached_along_a_free_path(scene: str) -> None:
    world = build_world(load_scene(scene))
    for k in range(len(world.scene.stations)):
        cap = capture_station(world, k)
        q, path = cap.joint_positions, cap.joint_path_to_capture
        env = collision_environment(world, k)
        exact = ConfigurationCheck(env)  # FCL on every body, no pre-filter
        print(scene, k, np.round(q, 2).tolist(), len(path), "rows")
        assert _inside(q) and abs(q[2]) <= np.pi
        assert elbow_up(q)[0], f"{scene} station {k}: elbow down"
        assert fcl_collisions(q, env) == [] and exact.free(q)
        assert path is not None and path.shape[1] == 6 and _inside(path)
        np.testing.assert_array_equal(path[-1], q)
        # every built-in station has a home and a path from it (else only q is kept)
        assert len(path) >= 2, f"{scene} station {k}: no path from home"
        target, _ = default_target(world, k)
        assert exact.free(path[0])
        np.testing.assert_allclose(path[0, 1:], home_configuration(target)[1:], atol=np.pi)
        fast = station_check(world, k)
        S = interpolate_joint_path(path, max_step_rad=0.01, lever_m=fast.lever_m, max_move_m=0.015)
        assert np.abs(np.diff(S, axis=0)).max() <= 0.01 + 1e-12
        assert fast.free_many(S).all()
        # the pre-filtered check agrees with plain FCL on a sample of the path's states
        sample = S[:: max(1, len(S) // 25)]
        assert all(exact.free(x) for x in sample)


def test_prefilter_agrees_with_exact_fcl() -> None:
    # seeded configurations about the capture and across the ranges, near the hull
    world = build_world(load_scene("hull_section"))
    fast = station_check(world, 0)
    exact = ConfigurationCheck(collision_environment(world, 0))
    _, _, q = station_configuration(world, 0)
    rng = np.random.default_rng(3)
    Q = np.vstack(
        [q + rng.normal(0.0, 0.3, (120, 6)), rng.uniform(UR10E.q_min, UR10E.q_max, (80, 6))]
    )
    Q = np.clip(Q, UR10E.q_min, UR10E.q_max)
    got = fast.free_many(Q)
    want = np.array([exact.free(x) for x in Q])
    assert 20 < got.sum() < len(Q) - 20  # both outcomes are exercised
    np.testing.assert_array_equal(got, want)


def test_prefilter_sees_a_body_inside_a_closed_obstacle() -> None:
    # FCL's mesh distance alone misses a body wholly inside a box; the pre-filter does not
    import trimesh

    from backend.planning import fcl_mesh

    q = np.array([np.pi, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0])
    box = trimesh.creation.box(extents=[6.0, 6.0, 6.0])  # the whole arm inside, far from its faces

    far = trimesh.Trimesh([[9.0, 9, 9], [9, 9.1, 9], [9.1, 9, 9]], [[0, 1, 2]])  # the "part"
    env = [fcl_mesh(far.vertices, far.faces), fcl_mesh(box.vertices, box.faces)]
    assert ConfigurationCheck(env).free(q)  # mesh distances only: the arm seems clear
    assert not ConfigurationCheck(env, meshes=[far, box]).free(q)


def test_interpolation_bounds_joint_steps_and_body_motion() -> None:
    check = station_check(build_world(load_scene("cfrp_plate")), 0)
    rng = np.random.default_rng(9)
    m = check.robot.model
    for _ in range(20):
        path = rng.uniform(UR10E.q_min, UR10E.q_max, (3, 6)) * 0.5
        S = interpolate_joint_path(path, max_step_rad=0.01, lever_m=check.lever_m, max_move_m=0.015)
        np.testing.assert_array_equal(S[0], path[0])
        np.testing.assert_array_equal(S[-1], path[-1])
        assert np.abs(np.diff(S, axis=0)).max() <= 0.01 + 1e-12
        # no cover-sphere centre (the robot's surface within a sphere radius) moves more
        # than the bound between neighbouring states
        F = frame_poses(S)
        x = (
            np.einsum("nsij,sj->nsi", F[:, m.frame, :3, :3], m.center_local)
            + F[:, m.frame][..., :3, 3]
        )
        assert np.linalg.norm(np.diff(x, axis=0), axis=-1).max() <= 0.015
        assert (np.abs(np.diff(S, axis=0)) @ check.lever_m).max() <= 0.015 + 1e-12


def test_lever_arms_bound_the_speed_of_every_body_point() -> None:
    check = station_check(build_world(load_scene("cfrp_plate")), 0)
    m = check.robot.model
    rng = np.random.default_rng(4)
    q = rng.uniform(UR10E.q_min, UR10E.q_max, (300, 6))
    for j in range(6):
        dq = np.zeros(6)
        dq[j] = 1e-6
        F0, F1 = frame_poses(q), frame_poses(q + dq)
        # the farthest point of each cover sphere from joint j moves at most R_j·Δ
        x0 = (
            np.einsum("nsij,sj->nsi", F0[:, m.frame, :3, :3], m.center_local)
            + F0[:, m.frame][..., :3, 3]
        )
        x1 = (
            np.einsum("nsij,sj->nsi", F1[:, m.frame, :3, :3], m.center_local)
            + F1[:, m.frame][..., :3, 3]
        )
        v = np.linalg.norm(x1 - x0, axis=-1) / 1e-6 + m.radius  # centre speed + the rim's
        assert v.max() <= check.lever_m[j] * (1 + 1e-6)


def test_path_search_goes_around_what_the_straight_line_hits() -> None:
    # hull_section station 1: the joint line from home to the capture (under the hull's
    # overhang) passes through the hull
    world = build_world(load_scene("hull_section"))
    check = station_check(world, 1)
    target, _ = default_target(world, 1)
    home = free_home(check, target)
    _, _, q = station_configuration(world, 1)
    assert home is not None and not check.path_free(np.stack([home, q]))
    path = joint_path_to(check, home, q)
    assert path is not None and 3 <= len(path) <= 6
    assert check.path_free(path) and _inside(path)
    exact = ConfigurationCheck(collision_environment(world, 1))
    S = interpolate_joint_path(path, max_step_rad=0.01, lever_m=check.lever_m, max_move_m=0.015)
    assert all(exact.free(x) for x in S[::10])
    np.testing.assert_array_equal(path[0], home)
    np.testing.assert_array_equal(path[-1], q)
    np.testing.assert_allclose(fk(path[-1]), fk(q))
