"""Random planning cases: reproducible, physically valid, obstacles clear of the part, regions
inside the image (sim.scenegen, sim.scene_draw, sim.region_draw)."""

from __future__ import annotations

from typing import Any

import coal
import numpy as np
import pytest
import trimesh

from backend.perception.roi import polygon_mask
from backend.robot import UR10E, fk, ik_tcp, load_tool_calibration
from sim.capture import capture_station
from sim.errors import SimError
from sim.part_draw import KINDS
from sim.plan_audit import contact_poses
from sim.region_draw import MIN_PART_SHARE, NEAR_WHOLE_IMAGE, draw_region, visible_part_mask
from sim.scene_draw import (
    PART_CLEARANCE_M,
    PEDESTAL_CLEARANCE_M,
    PEDESTAL_RADIUS_M,
    draw_scene,
)
from sim.scenegen import MIN_REACHABLE_SHARE, random_case, suite_case
from sim.world import World, build_world

N_SCENES = 40
SUPPORT = ("keel_block", "table", "trestle")


def scenes(seed: int = 11, n: int = N_SCENES) -> list[tuple[Any, dict[str, Any]]]:
    return [draw_scene(np.random.default_rng([seed, i]), f"t{i}") for i in range(n)]


@pytest.fixture(scope="module")
def drawn() -> list[tuple[Any, dict[str, Any], World]]:
    return [(s, info, build_world(s)) for s, info in scenes()]


def coal_bvh(mesh: trimesh.Trimesh) -> Any:
    m = coal.BVHModelOBBRSS()
    m.beginModel(len(mesh.faces), len(mesh.vertices))
    m.addVertices(np.asarray(mesh.vertices, dtype=np.float64))
    m.addTriangles(np.asarray(mesh.faces, dtype=np.int64))
    m.endModel()
    return m


def mesh_distance(a: trimesh.Trimesh, b: trimesh.Trimesh) -> float:
    """Exact distance between two triangle meshes (coal, not the FCL the generator uses)."""
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    eye = coal.Transform3s()
    return float(coal.distance(coal_bvh(a), eye, coal_bvh(b), eye, req, res))


def test_draws_are_reproducible_and_differ_between_cases() -> None:
    a = [s.model_dump() for s, _ in scenes(n=5)]
    b = [s.model_dump() for s, _ in scenes(n=5)]
    assert a == b
    assert len({str(s["part"]) for s in a}) == 5


def test_drawn_scenes_cover_every_kind_with_paint_and_obstacles(drawn: list[Any]) -> None:
    kinds = {s.part.kind for s, _, _ in drawn}
    assert kinds == set(KINDS)
    n_obst = [len(info["obstacles"]) for _, info, _ in drawn]
    assert set(n_obst) == {0, 1, 2, 3}
    assert any(i["dark"] for _, i, _ in drawn) and any(i["glossy"] for _, i, _ in drawn)
    assert any(s.specular for s, _, _ in drawn)
    for s, _, _ in drawn:
        assert len(s.stations) == 1
        assert all(0.0 <= c <= 1.0 for c in s.part.paint_rgb)


def test_obstacles_keep_clear_of_the_part_support_and_pedestal(drawn: list[Any]) -> None:
    checked = 0
    for scene, _, world in drawn:
        part = world.part_mesh_cell
        base = world.T_cell_base[0][:3, 3]
        assert base[2] >= 0.2 - 1e-9  # the robot stands above the floor
        supports = [o for o in world.obstacles if o.name.startswith(SUPPORT)]
        for o in world.obstacles:
            if o.name == "floor" or o.name.startswith(("part_support",)):
                continue
            d = mesh_distance(o.mesh, part)
            if o.name.startswith(SUPPORT):
                assert d > 0.0, (scene.name, o.name, d)  # the part rests a little above
                continue
            checked += 1
            assert d >= PART_CLEARANCE_M - 1e-6, (scene.name, o.name, d)
            assert not o.mesh.contains(part.vertices).any(), (scene.name, o.name)
            for s in supports:
                assert mesh_distance(o.mesh, s.mesh) > 0.0, (scene.name, o.name, s.name)
            ped = trimesh.creation.cylinder(
                radius=PEDESTAL_RADIUS_M, height=base[2] + 0.25, sections=64
            )
            ped.apply_translation([base[0], base[1], 0.5 * (base[2] + 0.25)])
            assert mesh_distance(o.mesh, ped) >= PEDESTAL_CLEARANCE_M - 1e-3, (scene.name, o.name)
    assert checked >= 30


def test_station_faces_the_part_from_outside_its_support(drawn: list[Any]) -> None:
    for scene, _, world in drawn:
        T_base_cell = world.T_base_cell(0)
        target = world.part.frame_at(scene.stations[0].look_at)[:3, 3]
        t_base = (T_base_cell @ world.T_cell_part @ np.r_[target, 1.0])[:3]
        yaw = np.arctan2(t_base[1], t_base[0])
        assert abs(yaw) <= np.radians(20) + 1e-6, (scene.name, yaw)  # base x toward the target
        assert 0.25 <= np.hypot(t_base[0], t_base[1]) <= 1.25, (scene.name, t_base)
        for o in world.obstacles:  # the base origin is outside every support and obstacle
            if o.name != "floor":
                assert not o.mesh.contains(world.T_cell_base[0][:3, 3][None])[0], o.name


@pytest.fixture(scope="module")
def captured() -> list[tuple[World, Any]]:
    out = []
    for i in range(4):
        rng = np.random.default_rng([5, i])
        scene, _ = draw_scene(rng, f"c{i}")
        world = build_world(scene)
        out.append((world, capture_station(world, 0, seed=i)))
    return out


def test_regions_lie_inside_the_image_and_select_enough_of_the_part(
    captured: list[tuple[World, Any]],
) -> None:
    u0, v0, u1, v1 = NEAR_WHOLE_IMAGE
    shapes, holes = set(), 0
    for i, (world, cap) in enumerate(captured):
        for j in range(5):
            r = draw_region(np.random.default_rng([i, j]), world, 0, cap)
            assert r is not None
            for poly in r.roi.polygons:
                assert np.all((poly[:, 0] >= u0 - 1e-9) & (poly[:, 0] <= u1 + 1e-9))
                assert np.all((poly[:, 1] >= v0 - 1e-9) & (poly[:, 1] <= v1 + 1e-9))
            H, W = cap.depth_m.shape
            outer = polygon_mask(r.roi.polygons[0], W, H)
            for hole in r.roi.polygons[1:]:  # holes inside the outer polygon: even-odd cuts
                hm = polygon_mask(hole, W, H)
                assert hm.any() and not (hm & ~outer).any()
                assert not r.roi.mask(W, H)[hm].any()
            vis = visible_part_mask(world, 0, cap)
            g = 8
            ii, jj = np.nonzero(vis)
            pu, pv = g // 2 + jj * g, g // 2 + ii * g
            ins = (pu >= u0) & (pu <= u1) & (pv >= v0) & (pv <= v1)
            share = r.roi.mask(W, H)[pv[ins], pu[ins]].mean()
            assert share >= MIN_PART_SHARE - 1e-9
            assert share == pytest.approx(r.part_share)
            shapes.add(r.shape)
            holes += r.n_holes
    assert shapes == {"rectangle", "polygon"} and holes > 0


class FreeChecker:
    """Says every configuration is free (reach then only needs IK): fast determinism tests."""

    def __init__(self) -> None:
        self.calls = 0

    def env_collides(self, q: Any, **kw: Any) -> np.ndarray:
        self.calls += 1
        return np.zeros(len(np.asarray(q).reshape(-1, 6)), dtype=bool)

    def self_collides(self, q: Any, **kw: Any) -> np.ndarray:
        return np.zeros(len(np.asarray(q).reshape(-1, 6)), dtype=bool)


class BlockedChecker(FreeChecker):
    def env_collides(self, q: Any, **kw: Any) -> np.ndarray:
        return ~super().env_collides(q, **kw)


def test_case_i_of_seed_s_is_always_the_same_scene() -> None:
    a = suite_case(3, 1, checker=lambda w, k: FreeChecker(), target_points=300)
    b = suite_case(3, 1, checker=lambda w, k: FreeChecker(), target_points=300)
    c = suite_case(3, 2, checker=lambda w, k: FreeChecker(), target_points=300)
    assert a.scene.model_dump() == b.scene.model_dump()
    assert [p.tolist() for p in a.roi.polygons] == [p.tolist() for p in b.roi.polygons]
    assert np.array_equal(a.truth.points, b.truth.points)
    assert np.array_equal(a.capture.depth_m, b.capture.depth_m)
    assert a.scene.model_dump()["part"] != c.scene.model_dump()["part"]


def test_invalid_draws_are_redrawn_and_reported() -> None:
    worlds: list[World] = []

    def first_blocked(world: World, k: int) -> FreeChecker:
        worlds.append(world)
        return BlockedChecker() if len(worlds) == 1 else FreeChecker()

    case = random_case(np.random.default_rng(4), checker=first_blocked, target_points=300)
    assert case.redraws == 1 and case.rejected[0].startswith("reach: 0%")
    assert case.world is worlds[1]
    with pytest.raises(SimError, match="no valid case in 3 draws"):
        random_case(
            np.random.default_rng(4),
            checker=lambda w, k: BlockedChecker(),
            max_draws=3,
            target_points=300,
        )


@pytest.mark.slow
def test_generated_case_is_valid_against_the_exact_truth() -> None:
    """The capture is collision-free and the reach witnesses put the probe on the true
    surface, normal to it, within the joint ranges and exactly clear of the true scene."""
    case = suite_case(0, 2, target_points=300)
    tr = case.truth
    assert tr.reachable_share >= MIN_REACHABLE_SHARE
    q0 = case.capture.joint_positions
    assert not case.checker.collides(q0[None])[0]
    q = tr.q_reach[tr.reachable]
    assert np.all((q >= UR10E.q_min) & (q <= UR10E.q_max))
    T = fk(q) @ load_tool_calibration("cw_probe").T_flange_tcp
    np.testing.assert_allclose(T[:, :3, 3], tr.points[tr.reachable], atol=1e-9)
    np.testing.assert_allclose(T[:, :3, 2], -tr.normals[tr.reachable], atol=1e-9)
    hit = case.checker.collides(
        q, margin_m=tr.margin_m, patch_centers=tr.points[tr.reachable], self_margin_m=0.0
    )
    assert not hit.any()
    # the samples lie on the true surface
    _, d, _ = trimesh.proximity.closest_point(case.world.part_mesh_in_base(0), tr.points)
    assert d.max() < 1e-6
    # an unreachable point has no free candidate: every branch at every yaw, checked here
    # without the ordering and rounds of the generator
    bad = np.nonzero(~tr.reachable)[0][:8]
    if bad.size:
        T = contact_poses(tr.points[bad], tr.normals[bad], case.capture.T_base_camera[:3, 0])
        ik = ik_tcp(T.reshape(-1, 4, 4))
        q = ik.q.reshape(bad.size, -1, 6)
        for i in range(bad.size):
            cand = q[i][np.all(np.isfinite(q[i]), axis=1)]
            if cand.size:
                p = np.broadcast_to(tr.points[bad[i]], (len(cand), 3))
                assert case.checker.collides(
                    cand, margin_m=tr.margin_m, patch_centers=p, self_margin_m=0.0
                ).all()
