"""Station captures put the robot in collision-free configurations (exact FCL truth)."""

from __future__ import annotations

from pathlib import Path

import fcl
import numpy as np
import pytest

from backend.planning.collision import CollisionChecker, FclRobot
from sim.capture import (
    ConfigurationCheck,
    collision_environment,
    elbow_up,
    reachable_camera_pose,
    station_configuration,
)
from sim.scene import load_scene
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
    env = collision_environment(world, 0)
    from backend.robot import load_tool_calibration
    from sim.capture import default_target

    cal = load_tool_calibration("cw_probe")
    target, normal = default_target(world, 0)
    free = ConfigurationCheck(env)
    _, _, q_free = reachable_camera_pose(target, normal, 1.0, cal.T_flange_camera, check=free)
    _, _, q_any = reachable_camera_pose(target, normal, 1.0, cal.T_flange_camera)
    assert free.free(q_free)
    assert fcl_collisions(q_free, env) == []
    # without the check the preferred branch is taken whatever it hits: here the tool
    # inside the base (the capture bug this search fixes)
    hits = fcl_collisions(q_any, env)
    print("unchecked:", np.round(q_any, 3), hits)
    assert hits and not np.allclose(q_any, q_free)
