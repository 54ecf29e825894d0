"""Judging plan documents against ground truth (sim.plan_eval, sim.plan_audit).

Synthetic plans built from forward kinematics with a checker whose collisions are known
(an interval of joint 1) test the bookkeeping; a real scene with the exact checker tests
that a configuration pushed into an obstacle is found.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from backend.core.transforms import make_T
from backend.robot import UR10E, fk, ik_tcp, load_tool_calibration, nearest_solution
from sim.plan_audit import RegionTruth, contact_poses, reachable_points
from sim.plan_eval import audit_plan, coverage
from sim.plan_motions import V1_STANDOFF_M, interpolate, motions, tcp_positions, tool_line
from tests.formats.support import complete_plan

CAL = load_tool_calibration("cw_probe")
Q0 = np.array([0.3, -1.7, 1.9, -1.8, -1.57, 0.2])
CAPTURE = np.array([0.0, -1.5, 1.5, -1.6, -1.57, 0.0])


class IntervalChecker:
    """Collides where joint 0 lies in [lo, hi] (margin widens the interval)."""

    def __init__(self, lo: float = np.inf, hi: float = np.inf) -> None:
        self.lo, self.hi = lo, hi
        self.patched = 0

    def env_collides(self, q: Any, *, margin_m: float = 0.0, patch_centers: Any = None, **kw: Any):
        q = np.asarray(q).reshape(-1, 6)
        if patch_centers is not None:
            self.patched += len(q)
        w = 10.0 * margin_m  # 1 cm of margin = 0.1 rad of joint 0
        return (q[:, 0] >= self.lo - w) & (q[:, 0] <= self.hi + w)

    def self_collides(self, q: Any, *, margin_m: float = 0.0) -> np.ndarray:
        return np.zeros(len(np.asarray(q).reshape(-1, 6)), dtype=bool)


def tool_pose(q: np.ndarray) -> np.ndarray:
    return fk(q)[0] @ CAL.T_flange_tcp


def standoff_config(q: np.ndarray, d: float) -> np.ndarray:
    states, ok = tool_line(q, tool_pose(q), -d)
    assert ok
    return states[-1]


def make_doc(version: int = 2, *, gap: float = 0.2, approach: bool = True) -> dict[str, Any]:
    """Two lines of 10 waypoints (joint 0 steps of 5 mrad), the second ``gap`` rad on."""
    q = np.repeat(Q0[None], 20, axis=0)
    q[:, 0] += 0.005 * np.arange(20) + np.r_[np.zeros(10), np.full(10, gap)]
    T = fk(q) @ CAL.T_flange_tcp
    wps = [
        {"index": k, "p": T[k, :3, 3].tolist(), "n": (-T[k, :3, 2]).tolist(), "segment": k // 10}
        for k in range(20)
    ]
    doc: dict[str, Any] = {
        "format": "hullscan.plan",
        "version": version,
        "options": {"margin_m": 0.01, "standoff_m": 0.05},
        "meta": {"capture_joint_positions": CAPTURE.tolist()} if version >= 2 else {},
        "waypoints": wps,
        "tool_poses": T.tolist(),
        "joint_path": q.tolist(),
        "approach": None,
        "timings_ms": {"total": 1234.0},
    }
    if version >= 2:
        a, b = standoff_config(q[9], 0.02), standoff_config(q[10], 0.02)
        doc["transfers"] = [
            {"before": 10, "kind": "line", "standoff_m": 0.02, "path": [a.tolist(), b.tolist()]}
        ]
    if approach:
        s = standoff_config(q[0], 0.05)
        path = [CAPTURE, s] if version >= 2 else [CAPTURE, s, q[0]]
        doc["approach"] = {"path": [p.tolist() for p in path], "standoff_m": 0.05}
    return complete_plan(doc) if version >= 2 else doc


def truth_along(doc: dict[str, Any], offsets: np.ndarray, reach: np.ndarray) -> RegionTruth:
    """Truth points at the waypoints' midpoints, moved ``offsets`` [m] across the path."""
    T = np.asarray(doc["tool_poses"])
    mid = 0.5 * (T[:-1, :3, 3] + T[1:, :3, 3])
    side = np.cross(T[1:, :3, 3] - T[:-1, :3, 3], T[:-1, :3, 2])
    pts = mid + offsets[:, None] * side / np.linalg.norm(side, axis=1, keepdims=True)
    m = len(pts)
    return RegionTruth(
        pts,
        -T[:-1, :3, 2],
        np.zeros((m, 2), dtype=np.int64),
        4,
        np.zeros(m, dtype=bool),
        reach,
        np.full((m, 6), np.nan),
        0.01,
        16 * m,
    )


def test_interpolate_steps_at_most_the_resolution_with_both_ends() -> None:
    d1, d2 = np.array([0.095, 0, 0, 0, 0, -0.033]), np.array([0.1, 0.004, 0, 0, 0, 0])
    path = np.array([Q0, Q0 + d1, Q0 + d2])
    S, seg = interpolate(path, 0.01)
    assert np.abs(np.diff(S[seg == 0], axis=0)).max() <= 0.01 + 1e-12
    assert np.allclose(S[0], path[0]) and np.allclose(S[-1], path[-1])
    assert (seg == 0).sum() == 11 and (seg == 1).sum() == 5


def test_tool_line_moves_the_tcp_straight_along_its_axis() -> None:
    T0 = tool_pose(Q0)
    states, ok = tool_line(Q0, T0, -0.03)
    assert ok and np.allclose(states[0], Q0)
    T = fk(states) @ CAL.T_flange_tcp
    s = np.einsum("ij,j->i", T[:, :3, 3] - T0[:3, 3], T0[:3, 2])
    assert s[-1] == pytest.approx(-0.03, abs=1e-9)
    off_axis = T[:, :3, 3] - T0[:3, 3] - s[:, None] * T0[:3, 2]
    assert np.abs(off_axis).max() < 1e-9
    assert np.abs(T[:, :3, :3] - T0[:3, :3]).max() < 1e-9
    assert np.abs(np.diff(states, axis=0)).max() < 0.01


def test_version_1_slides_short_segment_changes_and_lifts_long_ones() -> None:
    far, near = make_doc(1, gap=0.2), make_doc(1, gap=0.0)
    mv = motions(far, CAPTURE)
    assert mv.version == 1 and not mv.contact[9] and mv.contact[:9].all()
    assert [t.before for t in mv.transfers] == [10] and mv.transfers[0].path is None
    assert mv.transfers[0].standoff_m == V1_STANDOFF_M
    assert len(mv.approach) == 2  # the last vertex (in contact) is the descent
    assert motions(near, CAPTURE).contact.all()  # 5 mm apart: slid in contact
    with pytest.raises(ValueError, match="capture configuration"):
        motions(far)


def test_coverage_follows_the_contact_path_and_not_the_transfers() -> None:
    doc = make_doc(2, gap=0.2)
    off = np.full(19, 0.012)
    off[3] = 0.013  # just outside half the aperture
    tr = truth_along(doc, off, np.ones(19, dtype=bool))
    cov = coverage(tr, motions(doc), 0.0125)
    assert not cov[3] and not cov[9]  # [9] sits between the lines, over the transfer
    assert cov[np.r_[0:3, 4:9, 10:19]].all()
    # the same in version 1, where the gap makes the executor lift
    assert np.array_equal(coverage(tr, motions(make_doc(1), CAPTURE), 0.0125), cov)


def test_audit_of_a_clear_plan() -> None:
    doc = make_doc(2)
    off = np.zeros(19)
    reach = np.ones(19, dtype=bool)
    reach[9] = False  # not reachable: does not count against the coverage
    a = audit_plan(doc, truth_along(doc, off, reach), IntervalChecker())
    assert a.coverage == 1.0 and a.n_reachable == 18 and a.region_covered == pytest.approx(18 / 19)
    assert a.collisions == {"raster": 0, "transfer": 0, "approach": 0}
    assert a.n_motions == {"raster": 18, "transfer": 1, "approach": 1}
    assert a.approach_found and a.approach_free and a.approach_exists
    assert a.out_of_range == 0 and a.n_configurations == 1 + 20 + 2 + 2
    assert not any(a.inconsistent.values())
    assert a.plan_time_s == pytest.approx(1.234)


def test_audit_counts_each_colliding_motion_once() -> None:
    doc = make_doc(2)
    q = np.asarray(doc["joint_path"])
    tr = truth_along(doc, np.zeros(19), np.ones(19, bool))
    # waypoint 4 collides: both steps through it; steps of 5 mrad are checked at their ends
    a = audit_plan(doc, tr, IntervalChecker(q[4, 0], q[4, 0]))
    assert a.collisions["raster"] == 2
    assert a.first_collision["raster"]["at"] == 4 and not a.first_collision["raster"]["self"]
    tcp = np.asarray(doc["tool_poses"])[4, :3, 3]
    np.testing.assert_allclose(a.first_collision["raster"]["tcp"], tcp, atol=6e-5)
    assert audit_plan(doc, tr, IntervalChecker(q[4, 0] + 1e-3, q[4, 0] + 4e-3)).n_collisions == 0
    # a transfer whose joint path sweeps joint 0 through a 10 mrad interval
    mid = 0.5 * (q[9, 0] + q[10, 0])
    a = audit_plan(doc, tr, IntervalChecker(mid, mid + 0.0101))
    assert a.collisions == {"raster": 0, "transfer": 1, "approach": 0}
    assert list(a.first_collision) == ["transfer"] and a.first_collision["transfer"]["at"] == 10
    # the approach: its joint line crosses joint 0 = 0.15; the straight line then too
    a = audit_plan(doc, tr, IntervalChecker(0.15, 0.1601))
    assert a.collisions["approach"] == 1 and not a.approach_free and not a.approach_exists


def test_audit_finds_out_of_range_and_inconsistent_motions() -> None:
    doc = make_doc(2)
    doc["approach"]["path"][0] = (CAPTURE + np.r_[0.0, 0.0, 0.0, 0.0, 0.0, 0.5]).tolist()
    doc["transfers"][0]["path"].insert(1, (Q0 + np.r_[0, 0, 0, 0, 0, 7.0]).tolist())
    doc["transfers"][0]["times"].append(doc["transfers"][0]["times"][-1] + 1.0)
    a = audit_plan(doc, truth_along(doc, np.zeros(19), np.ones(19, bool)), IntervalChecker())
    assert a.out_of_range == 1
    assert a.inconsistent["approach_start"] == 1
    doc = make_doc(2)
    doc["transfers"][0]["path"][0] = (np.asarray(doc["transfers"][0]["path"][0]) + 0.01).tolist()
    doc["transfers"][0]["path"][-1] = (np.asarray(doc["joint_path"][10]) + 0.0).tolist()
    a = audit_plan(doc, truth_along(doc, np.zeros(19), np.ones(19, bool)), IntervalChecker())
    assert a.inconsistent["transfer_start"] == 1 and a.inconsistent["transfer_end"] == 1


def test_an_approach_exists_without_the_plan_having_one() -> None:
    doc = make_doc(2, approach=False)
    tr = truth_along(doc, np.zeros(19), np.ones(19, bool))
    a = audit_plan(doc, tr, IntervalChecker())
    assert not a.approach_found and a.approach_exists and a.n_motions["approach"] == 0
    # blocked within the margin (0.1 rad of joint 0 here) of the straight line
    blocked = IntervalChecker(CAPTURE[0] + 0.35, CAPTURE[0] + 0.35)
    assert not audit_plan(doc, tr, blocked).approach_exists
    with pytest.raises(ValueError, match="margin"):
        audit_plan(doc | {"options": {"margin_m": 0.02}}, tr, IntervalChecker())


def test_contact_poses_put_tool_z_into_the_surface_at_four_yaws() -> None:
    rng = np.random.default_rng(0)
    n = rng.normal(size=(50, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    p = rng.normal(size=(50, 3))
    T = contact_poses(p, n, np.array([1.0, 0.0, 0.0]))
    R = T[..., :3, :3]
    assert np.allclose(R.transpose(0, 1, 3, 2) @ R, np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(R), 1.0)
    assert np.allclose(T[:, :, :3, 2], -n[:, None], atol=1e-12)
    assert np.allclose(T[:, :, :3, 3], p[:, None])
    dots = np.einsum("nyi,nzi->nyz", T[..., :3, 0], T[..., :3, 0])
    assert np.allclose(dots[:, 0, 1], 0, atol=1e-12) and np.allclose(dots[:, 0, 2], -1)


def test_reach_is_the_first_free_in_range_candidate() -> None:
    T = tool_pose(Q0)[None]
    p, n = T[:, :3, 3], -T[:, :3, 2]
    ok, q = reachable_points(p, n, T[0, :3, 0], IntervalChecker(), q_ref=Q0, margin_m=0.01)
    assert ok[0] and np.allclose(q[0], Q0, atol=1e-9)  # the nearest candidate is Q0 itself
    # block every candidate with joint 0 near Q0's: another branch or yaw must be taken
    ok, q = reachable_points(
        p, n, T[0, :3, 0], IntervalChecker(Q0[0] - 0.05, Q0[0] + 0.05), q_ref=Q0, margin_m=0.0
    )
    cand = ik_tcp(contact_poses(p, n, T[0, :3, 0]).reshape(-1, 4, 4)).q.reshape(-1, 6)
    other = np.abs(((cand[:, 0] - Q0[0] + np.pi) % (2 * np.pi)) - np.pi) > 0.05
    assert ok[0] == bool(np.any(other & np.all(np.isfinite(cand), axis=1)))
    if ok[0]:
        assert abs(q[0, 0] - Q0[0]) > 0.05
        assert np.all((q[0] >= UR10E.q_min) & (q[0] <= UR10E.q_max))
        np.testing.assert_allclose(tcp_positions(q), p, atol=1e-9)
    all_blocked = IntervalChecker(-10.0, 10.0)
    ok, q = reachable_points(p, n, T[0, :3, 0], all_blocked, q_ref=Q0, margin_m=0.0)
    assert not ok[0] and np.isnan(q).all()


@pytest.fixture(scope="module")
def hull_truth() -> Any:
    from sim.scene import load_scene
    from sim.truth import TruthChecker
    from sim.world import build_world

    world = build_world(load_scene("hull_section"))
    return world, TruthChecker(world, 0, max_margin_m=0.02)


def test_a_configuration_pushed_into_an_obstacle_is_a_raster_collision(hull_truth: Any) -> None:
    """hull_section station 0: a plan of 3 free waypoints 1 cm apart on the true surface,
    then the middle one pushed into the hull."""
    world, checker = hull_truth
    T_base_part = world.T_base_cell(0) @ world.T_cell_part
    uv = np.array([[-0.62, 4.1], [-0.62, 4.11], [-0.62, 4.12]])
    p = (T_base_part @ np.c_[world.part.surface(uv), np.ones(3)].T).T[:, :3]
    n = world.part.normals(uv) @ T_base_part[:3, :3].T
    ok, q = reachable_points(
        p[:1], n[:1], np.array([0.0, 0.0, 1.0]), checker, q_ref=None, margin_m=0.01
    )
    assert ok.all()
    T = np.repeat(tool_pose(q[0])[None], 3, axis=0)  # the same orientation along the line
    T[:, :3, 3] = p
    q = np.stack([nearest_solution(ik_tcp(Tk).q[0], q[0]) for Tk in T])
    doc = complete_plan(
        {
            "options": {"margin_m": 0.01, "standoff_m": 0.05},
            "meta": {"capture_joint_positions": q[0].tolist()},
            "tool_poses": T.tolist(),
            "joint_path": q.tolist(),
            "timings_ms": {"total": 1.0},
        }
    )
    reach = np.ones(3, dtype=bool)
    tr = RegionTruth(p, n, np.zeros((3, 2), np.int64), 4, np.zeros(3, bool), reach, q, 0.01, 48)
    a = audit_plan(doc, tr, checker)
    assert a.collisions["raster"] == 0 and a.coverage == 1.0
    # the part is ignored only within the contact patch: the tool pushed 10 cm along its
    # axis (into the hull) at the middle waypoint collides on both steps through it
    q_in = ik_tcp(T[1] @ make_T(np.eye(3), [0.0, 0.0, 0.10]))
    doc["joint_path"][1] = nearest_solution(q_in.q[0], q[1]).tolist()
    a = audit_plan(doc, tr, checker)
    assert a.collisions["raster"] == 2
    assert a.first_collision["raster"]["clearance_m"] < 0
