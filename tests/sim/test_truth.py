"""Exact truth checks (sim/truth.py) against brute force on the true scene."""

from __future__ import annotations

import fcl
import numpy as np
import pytest
import trimesh

from backend.core.transforms import invert_T, so3_exp
from backend.planning import FclRobot, fcl_mesh
from backend.planning.geometry import frame_poses, point_primitive_distance
from backend.robot import ik_flange, load_tool_calibration
from sim.capture import collision_environment
from sim.errors import SimError
from sim.scene import ObstacleModel, Pose, load_scene
from sim.triangles import clip_outside_ball, closest_point_on_triangles
from sim.truth import TruthChecker
from sim.world import World, build_world


@pytest.fixture(scope="module")
def world() -> World:
    return build_world(load_scene("hull_section"))


@pytest.fixture(scope="module")
def truth(world: World) -> TruthChecker:
    return TruthChecker(world, 0)


def tool_on_part(
    world: World, n: int, seed: int, offset_m: tuple[float, float] = (-0.05, 0.2)
) -> tuple[np.ndarray, np.ndarray]:
    """Configurations (M, 6) with the tcp near the true part surface (tilted, moved out
    along the normal by ``offset_m``, every IK branch) and the surface point (M, 3) of
    each."""
    rng = np.random.default_rng(seed)
    mesh = world.part_mesh_in_base(0)
    pts, fi = trimesh.sample.sample_surface(mesh, n, seed=seed)
    nrm = mesh.face_normals[fi]
    nrm *= np.where(np.einsum("ij,ij->i", nrm, -pts) < 0, -1.0, 1.0)[:, None]  # toward the base
    cal = load_tool_calibration("cw_probe")
    T = np.tile(np.eye(4), (n, 1, 1))
    z = -nrm
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    T[:, :3, :3] = np.stack([x, np.cross(z, x), z], axis=2) @ so3_exp(rng.normal(0, 0.25, (n, 3)))
    T[:, :3, 3] = pts - rng.uniform(*offset_m, n)[:, None] * z
    ik = ik_flange(T @ invert_T(cal.T_flange_tcp))
    i, b = np.nonzero(ik.valid)
    return ik.q[i, b], pts[i]


def brute_env_distance(world: World, q: np.ndarray) -> np.ndarray:
    """(N,) smallest FCL distance (−1 in contact) of every body but the base to the
    part, obstacles and floor (their triangle meshes)."""
    env = collision_environment(world, 0)
    robot = FclRobot()
    out = np.empty(len(q))
    for i, qi in enumerate(q):
        robot.set_configuration(qi)
        best = np.inf
        for o, p in zip(robot.objects, robot.model.primitives, strict=True):
            if p.frame == 0:
                continue
            for e in env:
                best = min(best, fcl.distance(o, e, fcl.DistanceRequest(), fcl.DistanceResult()))
        out[i] = best
    return out


def test_clearance_matches_fcl_and_the_prefilter_agrees(world: World, truth: TruthChecker) -> None:
    rng = np.random.default_rng(0)
    q_near, _ = tool_on_part(world, 40, seed=1)
    q = np.concatenate([q_near, rng.uniform(-np.pi, np.pi, (80, 6))])
    d = truth.env_clearance(q)
    brute = brute_env_distance(world, q)
    contact = brute < 0
    print(f"{len(q)} configurations, {contact.sum()} in contact")
    assert 20 < contact.sum() < len(q) - 20
    assert np.array_equal(d <= 0, contact)
    # python-fcl stops its GJK a little early (measured ≤ 8 µm too far at 0.3 m)
    assert np.allclose(d[~contact], brute[~contact], rtol=0, atol=2e-5)
    for margin in (0.0, 0.01, 0.05):
        assert np.array_equal(truth.env_collides(q, margin_m=margin), d <= margin)


def test_self_collision_matches_fcl_pairs(truth: TruthChecker) -> None:
    rng = np.random.default_rng(2)
    q = rng.uniform(-np.pi, np.pi, (300, 6))
    robot = FclRobot()
    brute = np.zeros(len(q), dtype=bool)
    for i, qi in enumerate(q):
        robot.set_configuration(qi)
        brute[i] = any(
            fcl.collide(
                robot.objects[a], robot.objects[b], fcl.CollisionRequest(), fcl.CollisionResult()
            )
            for a, b in robot.model.self_pairs
        )
    got = truth.self_collides(q)
    assert 10 < brute.sum() < len(q) - 10
    assert np.array_equal(got, brute)
    # the margin only ever adds collisions
    assert np.all(truth.self_collides(q, margin_m=0.02) >= got)


def test_patch_rule_against_dense_samples_outside_the_ball(
    world: World, truth: TruthChecker
) -> None:
    """Tool bodies see the part outside the patch ball: compared with the exact distance
    to the part's triangles that lie wholly outside the ball plus 0.4 mm samples of the
    others outside it (the truth keeps a ≤ 1 mm fringe inside, so it may be up to
    that much lower, never higher)."""
    rho = 0.035
    q, w = tool_on_part(world, 12, seed=3, offset_m=(-0.002, 0.01))
    got = truth.env_clearance(q, patch_centers=w, patch_radius_m=rho)
    cal = load_tool_calibration("cw_probe")
    robot = FclRobot(cal)
    prims = robot.model.primitives
    part = world.part_mesh_in_base(0)
    tris = np.asarray(part.triangles)
    env = collision_environment(world, 0)
    F = frame_poses(q)
    brute = np.empty(len(q))
    for i in range(len(q)):
        robot.set_configuration(q[i])
        near = np.linalg.norm(tris - w[i], axis=2).min(axis=1) < rho + 0.05
        outside = fcl_mesh(part.vertices, part.faces[~near])
        best = np.inf
        for o, p in zip(robot.objects, prims, strict=True):
            if p.frame == 0:
                continue
            objs = [*env[1:], outside] if p.is_tool else env
            for e in objs:
                best = min(best, fcl.distance(o, e, fcl.DistanceRequest(), fcl.DistanceResult()))
        s = grid_samples(tris[near], 0.0004)
        s = s[np.linalg.norm(s - w[i], axis=1) > rho]
        for p in prims:
            if p.is_tool and len(s):
                best = min(best, float(point_primitive_distance(p, F[i, p.frame], s).min()))
        brute[i] = best
    pos = brute > 0
    print("patch: truth − brute [mm]", np.round(1e3 * (got - brute)[pos], 2))
    assert pos.sum() >= 5
    assert np.all(got[pos] <= brute[pos] + 1e-6)
    assert np.all(got[pos] >= brute[pos] - 0.001)
    assert np.array_equal(truth.env_collides(q, patch_centers=w, margin_m=0.01), got <= 0.01)
    # the patch is what clears them: without it the probe touches the part
    assert (truth.env_clearance(q) > 0).sum() < pos.sum()


def grid_samples(tris: np.ndarray, spacing_m: float) -> np.ndarray:
    """Points of a barycentric grid on every triangle (T, 3, 3), no two neighbours farther
    apart than ``spacing_m``."""
    out = []
    for t in tris:
        k = int(np.ceil(np.linalg.norm(t - np.roll(t, 1, axis=0), axis=1).max() / spacing_m))
        i, j = np.nonzero(np.add.outer(np.arange(k + 1), np.arange(k + 1)) <= k)
        out.append(t[0] + np.outer(i / k, t[1] - t[0]) + np.outer(j / k, t[2] - t[0]))
    return np.concatenate(out)


def test_a_body_inside_a_box_obstacle_collides(world: World) -> None:
    """A body wholly inside a closed obstacle touches none of its faces, yet collides."""
    q = np.array([[0.3, -1.2, 1.4, -1.8, -1.57, 0.0]])
    F = frame_poses(q)
    T_base_cell = world.T_base_cell(0)
    wrist_cell = (invert_T(T_base_cell) @ F[0, 5])[:3, 3]
    box = ObstacleModel(
        name="crate", type="box", size=(0.4, 0.4, 0.4), pose=Pose(xyz=tuple(wrist_cell))
    )
    scene = world.scene.model_copy(update={"obstacles": [*world.scene.obstacles, box]})
    w2 = build_world(scene)
    t = TruthChecker(w2, 0)
    assert t.env_clearance(q)[0] < -0.05
    assert t.env_collides(q)[0]
    assert t.collides(q)[0]


def test_path_collisions_flags_the_segment_that_enters_the_part(
    world: World, truth: TruthChecker
) -> None:
    q_in, _ = tool_on_part(world, 10, seed=4, offset_m=(-0.03, -0.01))  # probe in the hull
    q_out, _ = tool_on_part(world, 10, seed=4, offset_m=(0.15, 0.2))
    hit = q_in[truth.env_clearance(q_in) <= 0][0]
    free = q_out[~truth.collides(q_out, margin_m=0.05)][0]
    res = truth.path_collisions(np.stack([free, free + 0.001, hit]), resolution_rad=0.01)
    assert res.segment_collides.tolist() == [False, True]
    assert res.first > 0 and res.segment[res.first] == 1
    assert np.abs(np.diff(res.states, axis=0)).max() <= 0.01 + 1e-12
    assert np.array_equal(res.collides, truth.collides(res.states))


def test_clip_outside_ball_keeps_everything_outside_and_at_most_a_fringe_inside() -> None:
    rng = np.random.default_rng(5)
    tris = rng.uniform(-0.05, 0.05, (40, 3, 3))
    w, rho = np.zeros(3), 0.03
    kept = clip_outside_ball(tris, w, rho, edge_m=0.002)
    # points of the original outside the ball are covered by the kept pieces
    bary = rng.dirichlet(np.ones(3), (40, 500))
    pts = np.einsum("tsk,tki->tsi", bary, tris).reshape(-1, 3)
    pts = pts[np.linalg.norm(pts, axis=1) > rho + 1e-9]
    # distance of each such point to the kept pieces is 0
    n = len(pts)
    best = np.full(n, np.inf)
    for t in kept:
        cp = closest_point_on_triangles(pts, *(np.broadcast_to(t[k], (n, 3)) for k in range(3)))
        best = np.minimum(best, np.linalg.norm(cp - pts, axis=1))
    assert best.max() < 1e-9
    # nothing kept lies deeper than the fringe inside the ball
    pk = np.einsum("tsk,tki->tsi", rng.dirichlet(np.ones(3), (len(kept), 20)), kept).reshape(-1, 3)
    assert np.linalg.norm(pk, axis=1).min() > rho - 0.002


def test_closest_point_on_triangles_matches_dense_sampling() -> None:
    rng = np.random.default_rng(6)
    a, b, c = (rng.normal(size=(300, 3)) for _ in range(3))
    p = rng.normal(size=(300, 3)) * 2
    cp = closest_point_on_triangles(p, a, b, c)
    bary = rng.dirichlet(np.ones(3), 4000)
    S = bary[None, :, 0, None] * a[:, None] + bary[None, :, 1, None] * b[:, None]
    S += bary[None, :, 2, None] * c[:, None]
    brute = np.linalg.norm(S - p[:, None], axis=2).min(axis=1)
    d = np.linalg.norm(cp - p, axis=1)
    assert np.all(d <= brute + 1e-12)
    assert np.allclose(d, brute, atol=0.05)


def test_bad_inputs_are_refused(world: World, truth: TruthChecker) -> None:
    with pytest.raises(SimError, match="station 7 does not exist"):
        TruthChecker(world, 7)
    with pytest.raises(SimError, match="patch_centers must be"):
        truth.env_clearance(np.zeros((2, 6)), patch_centers=np.zeros((3, 3)))
    with pytest.raises(SimError, match="margin_m must be in"):
        truth.env_collides(np.zeros((1, 6)), margin_m=0.5)
    with pytest.raises(SimError, match="at least 2 configurations"):
        truth.path_collisions(np.zeros((1, 6)))
