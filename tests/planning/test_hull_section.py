"""Acceptance on the built-in ``hull_section`` scene, station 0 (issue 4).

An ROI of about 1.0 × 0.5 m of the hull seen from station 0 with an inner polygon drawn
around the port hole inside it; ground truth from the simulator: the true part surface
(``truth/part_base.ply``), the hole's true rim, and exact FCL geometry of the part and
the dry-dock obstacles.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

sim_capture = pytest.importorskip("sim.capture")

import fcl  # noqa: E402
import open3d as o3d  # noqa: E402
import trimesh  # noqa: E402

from backend.core.transforms import invert_T, so3_exp, transform_points  # noqa: E402
from backend.perception.capture import Capture, load_capture  # noqa: E402
from backend.perception.cloud import PixelCloud, cloud_from_capture, project_to_pixels  # noqa: E402
from backend.perception.roi import Roi, polygon_mask, rectangle  # noqa: E402
from backend.planning import CollisionChecker, FclRobot, Plan, make_plan  # noqa: E402
from backend.planning.freespace import FreeSpace  # noqa: E402
from backend.planning.geometry import point_segment_distance  # noqa: E402
from backend.planning.raster import raster_path  # noqa: E402
from backend.robot import RobotModel, ik_flange  # noqa: E402
from sim.scene import load_scene  # noqa: E402
from sim.world import World, build_world  # noqa: E402
from tests.perception.synthetic import sigma_z  # noqa: E402

APERTURE = 0.025
HOLE_POLYGON_RADIUS = 0.12  # the operator's inner polygon, drawn a little outside the hole


@dataclass
class HullSection:
    world: World
    capture: Capture
    cloud: PixelCloud
    roi: Roi
    hole_center: np.ndarray  # (3,) base frame, on the surface
    hole_radius: float
    hole_polygon_px: np.ndarray
    truth: trimesh.Trimesh
    env: list[Any]


def station_hole(world: World, T_base_part: np.ndarray) -> int:
    """Index of the port hole nearest the station's base (the one in its view)."""
    d = [
        np.linalg.norm(transform_points(T_base_part, h.T_part_patch[:3, 3][None])[0])
        for h in world.part.holes
    ]
    return int(np.argmin(d))


@pytest.fixture(scope="module")
def hs(tmp_path_factory: pytest.TempPathFactory) -> HullSection:
    d: Path = tmp_path_factory.mktemp("hull_section")
    world = build_world(load_scene("hull_section"))
    T_base_part = world.T_base_cell(0) @ world.T_cell_part
    k = station_hole(world, T_base_part)  # the port hole in station 0's view
    hole = world.part.holes[k]
    centre = transform_points(T_base_part, hole.T_part_patch[:3, 3][None])[0]
    cap_sim = sim_capture.capture_station(world, 0, distance=1.0)
    sim_capture.write_capture(cap_sim, d)
    cap = load_capture(d)
    cloud = cloud_from_capture(cap)
    Z = float(np.median(cap.depth_m[cap.depth_m > 0]))
    f = cap.intrinsics.K[0, 0]
    w, h = 1.0 * f / Z, 0.5 * f / Z  # about 1.0 m × 0.5 m of surface
    a = np.linspace(0, 2 * np.pi, 48, endpoint=False)
    ring = world.part.lift(
        hole.T_part_patch, HOLE_POLYGON_RADIUS * np.column_stack([np.cos(a), np.sin(a)])
    )
    ring_px = project_to_pixels(cloud, transform_points(T_base_part, ring))
    # the image-centred rectangle, shifted so that the hole's polygon lies inside it
    u0, v0 = 640 - w / 2, 360 - h / 2
    u0 = float(np.clip(u0, ring_px[:, 0].max() + 15 - w, ring_px[:, 0].min() - 15))
    v0 = float(np.clip(v0, ring_px[:, 1].max() + 15 - h, ring_px[:, 1].min() - 15))
    outer = rectangle(u0, v0, u0 + w, v0 + h)
    assert polygon_mask(outer, 1280, 720)[polygon_mask(ring_px, 1280, 720)].all()
    truth = trimesh.load_mesh(d / "truth" / "part_base.ply", process=False)
    return HullSection(
        world,
        cap,
        cloud,
        Roi((outer, ring_px)),
        centre,
        float(hole.half_extents_m[0]),
        ring_px,
        truth,
        sim_capture.collision_environment(world, 0),
    )


@pytest.fixture(scope="module")
def plan(hs: HullSection) -> Plan:
    return make_plan(hs.capture, hs.roi)


def distance_to_truth(hs: HullSection, pts: np.ndarray) -> np.ndarray:
    rs = o3d.t.geometry.RaycastingScene()
    rs.add_triangles(
        o3d.core.Tensor(hs.truth.vertices.astype(np.float32)),
        o3d.core.Tensor(hs.truth.faces.astype(np.uint32)),
    )
    return np.asarray(rs.compute_distance(o3d.core.Tensor(pts.astype(np.float32))).numpy())


def test_roi_is_about_1_by_0_5_m_and_holds_the_port_hole(hs: HullSection, plan: Plan) -> None:
    p = plan.raster.points
    ext = np.ptp(p @ np.linalg.svd(p - p.mean(0))[2].T, axis=0)
    print(f"ROI extent on the surface [m]: {ext[0]:.2f} × {ext[1]:.2f}")
    assert 0.85 < ext[0] < 1.2 and 0.4 < ext[1] < 0.65
    r = np.linalg.norm(p - hs.hole_center, axis=1)
    assert r.min() < HOLE_POLYGON_RADIUS + 0.03  # waypoints run right around the hole


def test_waypoints_on_the_true_surface_within_3_sigma(hs: HullSection, plan: Plan) -> None:
    pts = plan.raster.points
    d = distance_to_truth(hs, pts)
    depth = (pts - hs.capture.T_base_camera[:3, 3]) @ hs.capture.T_base_camera[:3, 2]
    s = sigma_z(depth, hs.capture.intrinsics.K[0, 0])
    print(
        f"hull_section st0: {len(pts)} waypoints on {plan.meta['n_lines']} lines; distance to "
        f"truth [mm] median {1e3 * np.median(d):.3f} p95 {1e3 * np.percentile(d, 95):.3f} "
        f"p99 {1e3 * np.percentile(d, 99):.3f} max {1e3 * d.max():.3f}; "
        f"3σ {1e3 * 3 * s.min():.2f}-{1e3 * 3 * s.max():.2f}; d/σ p95 "
        f"{np.percentile(d / s, 95):.2f} max {np.max(d / s):.2f}"
    )
    assert np.all(d <= 3 * s)


def test_no_gap_between_adjacent_lines_wider_than_the_aperture(hs: HullSection, plan: Plan) -> None:
    r = plan.raster
    pts = np.asarray(trimesh.proximity.closest_point(hs.truth, r.points)[0])  # on the truth
    seg = r.segment
    seg_end = np.r_[True, seg[1:] != seg[:-1]] | np.r_[seg[1:] != seg[:-1], True]
    near_hole = np.linalg.norm(pts - hs.hole_center, axis=1) < HOLE_POLYGON_RADIUS + APERTURE
    worst, gaps = 0.0, []
    for a, b in itertools.pairwise(np.unique(r.line)):
        ia, ib = np.nonzero(r.line == a)[0], np.nonzero(r.line == b)[0]
        # B as a polyline (consecutive waypoints of one segment)
        link = ib[:-1][seg[ib[1:]] == seg[ib[:-1]]]
        s0, s1 = pts[link], pts[link + 1]
        A = pts[ia]
        d = point_segment_distance(
            np.repeat(A, len(link), 0), np.tile(s0, (len(A), 1)), np.tile(s1, (len(A), 1))
        ).reshape(len(A), len(link))
        j = np.argmin(np.linalg.norm(A[:, None] - pts[ib][None], axis=2), axis=1)
        inner = ~seg_end[ib[j]] & ~near_hole[ia]
        if inner.any():
            g = float(d.min(axis=1)[inner].max())
            gaps.append(g)
            worst = max(worst, g)
    print(
        f"gaps between adjacent lines on the true surface [mm]: median "
        f"{1e3 * np.median(gaps):.2f} max {1e3 * worst:.2f} (aperture {1e3 * APERTURE:.0f})"
    )
    assert worst <= APERTURE
    assert worst > 0.010  # lines were reduced, not kept at pixel spacing


def test_no_waypoint_inside_the_port_hole(hs: HullSection, plan: Plan) -> None:
    r = plan.raster
    import cv2

    poly = polygon_mask(hs.hole_polygon_px, 1280, 720).astype(np.uint8)
    poly = cv2.erode(poly, np.ones((3, 3), np.uint8)).astype(bool)  # waypoint pixels round
    uv = np.rint(r.pixels).astype(int)
    assert not poly[uv[:, 1], uv[:, 0]].any()
    d = np.linalg.norm(r.points - hs.hole_center, axis=1)
    print(
        f"nearest waypoint to the hole centre: {1e3 * d.min():.1f} mm (hole r = {hs.hole_radius})"
    )
    assert d.min() > hs.hole_radius
    # the lines through the hole are split into two segments each
    assert np.unique(r.segment).size > np.unique(r.line).size


def test_plan_has_an_approach_from_the_capture_configuration(hs: HullSection, plan: Plan) -> None:
    doc = plan.to_dict()
    print("timings_ms", doc["timings_ms"], "rejected", len(doc["rejected"]))
    assert doc["meta"]["approach_error"] is None
    ap = doc["approach"]
    assert ap is not None
    assert np.allclose(ap["path"][0], hs.capture.joint_positions)
    model = RobotModel("cw_probe")
    # it ends at the standoff above the first waypoint, on its configuration's branch
    T_up = np.asarray(doc["tool_poses"][0])
    T_up[:3, 3] -= ap["standoff_m"] * T_up[:3, 2]
    assert np.allclose(model.frame_pose(ap["path"][-1], "tcp"), T_up, atol=1e-6)
    assert len(doc["joint_path"]) > 0.95 * doc["meta"]["n_raster_waypoints"]
    for k in np.linspace(0, len(doc["joint_path"]) - 1, 25).astype(int):
        assert np.allclose(
            model.frame_pose(doc["joint_path"][k], "tcp"), doc["tool_poses"][k], atol=1e-6
        )


def near_part_configs(hs: HullSection, n: int, seed: int) -> np.ndarray:
    """Configurations with the tool near the ROI: waypoint poses moved along and tilted
    about the normal, every IK branch, half of them with joint-space jitter.

    Every sampled configuration is kept, also those whose tool or arm leaves the camera's
    view or goes through the hull beyond the image's edge (the pre-check's free-space
    carving must catch those).
    """
    rng = np.random.default_rng(seed)
    r = raster_path(hs.cloud, hs.roi.mask(1280, 720), spacing_m=0.05, step_m=0.05)
    cal = load_cal()
    out: list[np.ndarray] = []
    while sum(len(x) for x in out) < n:
        k = rng.integers(0, len(r), 256)
        T = r.T_base_tcp[k].copy()
        T[:, :3, :3] = T[:, :3, :3] @ so3_exp(rng.normal(0, 0.35, (k.size, 3)))
        T[:, :3, 3] -= rng.uniform(-0.12, 0.25, k.size)[:, None] * T[:, :3, 2]
        ik = ik_flange(T @ invert_T(cal.T_flange_tcp))
        q = ik.q[ik.valid]
        q = q + rng.normal(0, 0.08, q.shape) * (rng.random((len(q), 1)) < 0.5)
        out.append(q)
    return np.concatenate(out)[:n]


def outside_view(hs: HullSection, q: np.ndarray) -> np.ndarray:
    """(N,) True where a tool body's centre projects outside the image (60 px margin)
    or lies closer than 0.3 m to the camera plane."""
    from backend.planning.geometry import frame_poses, primitives

    tool = [p for p in primitives(load_cal()) if p.is_tool]
    F = frame_poses(q)
    centres = np.stack([(F[:, p.frame] @ p.T_frame_prim)[:, :3, 3] for p in tool], axis=1)
    uv = project_to_pixels(hs.cloud, centres.reshape(-1, 3)).reshape(len(q), -1, 2)
    z = (centres - hs.capture.T_base_camera[:3, 3]) @ hs.capture.T_base_camera[:3, 2]
    seen = np.all(
        (uv[..., 0] > 60) & (uv[..., 0] < 1220) & (uv[..., 1] > 60) & (uv[..., 1] < 660), axis=1
    ) & np.all(z > 0.3, axis=1)
    return np.asarray(~seen)


def load_cal():  # type: ignore[no-untyped-def]
    from backend.robot import load_tool_calibration

    return load_tool_calibration("cw_probe")


def fcl_truth(hs: HullSection, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact FCL: (N,) any body (the base link excepted) touching the part or an obstacle,
    and (N,) any pair of bodies ≥ 3 links apart touching each other."""
    robot = FclRobot()
    pairs = robot.model.self_pairs
    env_hit = np.zeros(len(q), dtype=bool)
    self_hit = np.zeros(len(q), dtype=bool)
    req = fcl.CollisionRequest()
    for i, qi in enumerate(q):
        robot.set_configuration(qi)
        for o, p in zip(robot.objects, robot.model.primitives, strict=True):
            if p.frame == 0:
                continue
            if any(fcl.collide(o, e, req, fcl.CollisionResult()) for e in hs.env):
                env_hit[i] = True
                break
        for a, b in pairs:
            if fcl.collide(robot.objects[a], robot.objects[b], req, fcl.CollisionResult()):
                self_hit[i] = True
                break
    return env_hit, self_hit


def compare(hs: HullSection, n: int, seed: int) -> dict[str, float]:
    checker = CollisionChecker(hs.cloud.points, free_space=FreeSpace.from_cloud(hs.cloud))
    q = near_part_configs(hs, n, seed)
    flagged = checker.check(q).collides
    env_hit, self_hit = fcl_truth(hs, q)
    truth = env_hit | self_hit
    out = outside_view(hs, q)
    res = {
        "n": len(q),
        "tool_outside_view": int(out.sum()),
        "true_collisions_tool_outside_view": int((truth & out).sum()),
        "true_collisions": int(truth.sum()),
        "true_env": int(env_hit.sum()),
        "true_self": int(self_hit.sum()),
        "missed": int((truth & ~flagged).sum()),
        "false_positives": int((flagged & ~truth).sum()),
        "free": int((~truth).sum()),
        "false_positives_tool_outside_view": int((flagged & ~truth & out).sum()),
        "carved": int(checker.stats["carved"]),
    }
    print(res)
    return res


def test_precheck_misses_no_collision_against_fcl_truth(hs: HullSection) -> None:
    res = compare(hs, 600, seed=1)
    assert res["true_collisions"] > 50
    assert res["missed"] == 0
    assert res["false_positives"] < 0.5 * res["free"]


@pytest.mark.slow
def test_precheck_misses_no_collision_on_10000_configurations(hs: HullSection) -> None:
    res = compare(hs, 10_000, seed=2)
    assert res["missed"] == 0
    assert res["false_positives"] < 0.5 * res["free"]
