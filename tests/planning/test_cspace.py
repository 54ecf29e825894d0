"""Alg. 3 on the synthetic hull: IK sets, chains, start strategies, rejections."""

from __future__ import annotations

import numpy as np
import pytest

from backend.planning.collision import CollisionChecker
from backend.planning.cspace import (
    StartCandidate,
    choose_start,
    greedy_chains,
    preplan,
)
from backend.planning.errors import PlanInputError
from backend.planning.raster import raster_path
from backend.robot import RobotModel
from tests.perception.synthetic import HullScene
from tests.planning.conftest import HOLE, HullCase, make_case


@pytest.fixture(scope="module")
def setup(hull_case: HullCase):  # type: ignore[no-untyped-def]
    r = raster_path(hull_case.cloud, hull_case.roi.mask(1280, 720))
    ch = CollisionChecker(hull_case.cloud.points)
    return r, ch


def test_joint_path_reproduces_tool_poses_through_urdf(setup, hull_case: HullCase) -> None:  # type: ignore[no-untyped-def]
    r, ch = setup
    plan = preplan(r.T_base_tcp, ch, segment=r.segment, q_current=hull_case.capture.joint_positions)
    assert plan.waypoint_index.size == len(r)  # nothing rejected on the open hull
    model = RobotModel("cw_probe")
    idx = np.linspace(0, len(plan.waypoint_index) - 1, 60).astype(int)
    for k in idx:
        T = model.frame_pose(plan.joint_path[k], "tcp")
        T_ref = r.T_base_tcp[plan.waypoint_index[k]]
        assert np.allclose(T[:3, 3], T_ref[:3, 3], atol=1e-6)
        assert np.allclose(T[:3, :3], T_ref[:3, :3], atol=1e-6)
    # no joint jumps between consecutive waypoints of a line
    seg = r.segment[plan.waypoint_index]
    steps = np.linalg.norm(np.diff(plan.joint_path, axis=0), axis=1)
    within = seg[1:] == seg[:-1]
    print(f"largest joint step within a line: {steps[within].max():.4f} rad")
    assert steps[within].max() < 0.25  # a branch or wrap change is > 1 rad
    assert np.all(np.abs(plan.joint_path) <= 2 * np.pi + 1e-9)
    # every configuration in the path is collision-free for the checker
    assert ch.free(plan.joint_path, tool_env=False).all()


@pytest.fixture(scope="module")
def blocked():  # type: ignore[no-untyped-def]
    # Fig. 4.12: a support post stands in front of the hull inside the region; the
    # waypoints around it cannot be reached without the tool or arm hitting it.
    case = make_case(HullScene(holes=[HOLE], post=(1.02, -0.05, 0.04, 0.12)))
    r = raster_path(case.cloud, case.roi.mask(1280, 720))
    ch = CollisionChecker(case.cloud.points)
    return case, r, ch


def test_fig_4_12_colliding_waypoints_are_rejected(blocked) -> None:  # type: ignore[no-untyped-def]
    case, r, ch = blocked
    plan = preplan(r.T_base_tcp, ch, segment=r.segment, q_current=case.capture.joint_positions)
    reasons = {x.reason for x in plan.rejected}
    print({k: sum(x.reason == k for x in plan.rejected) for k in reasons})
    assert "collision" in reasons
    rej = np.array([x.index for x in plan.rejected if x.reason == "collision"])
    # the rejected ones are those near the post standing in front of the hull
    p = r.points[rej]
    assert np.all(np.hypot(p[:, 1] + 0.05, p[:, 2] - 0.1) < 0.35)
    assert plan.waypoint_index.size > 0.5 * len(r)
    assert not np.isin(rej, plan.waypoint_index).any()


def test_three_strategies_choose_different_starts(blocked) -> None:  # type: ignore[no-untyped-def]
    case, r, ch = blocked
    # A tight L (0.08 rad per 10 mm step) makes the chains of some branches break early.
    L = 0.08
    base = preplan(
        r.T_base_tcp,
        ch,
        segment=r.segment,
        q_current=case.capture.joint_positions,
        jump_threshold=L,
    )
    print([(c.branch, c.gen_count, round(c.cost, 2)) for c in base.candidates])
    gens = np.array([c.gen_count for c in base.candidates])
    short = [i for i, c in enumerate(base.candidates) if c.gen_count < gens.max()]
    assert short, "expected some starts whose chain breaks early"
    # the robot stands at a start whose chain breaks: closest picks it, longest the
    # nearest full chain, shortest the cheapest full chain
    q_now = base.candidates[short[0]].q
    chosen = {}
    rejected_jump = {}
    for s in ("closest", "longest", "shortest"):
        p = preplan(
            r.T_base_tcp, ch, segment=r.segment, q_current=q_now, strategy=s, jump_threshold=L
        )
        chosen[s] = p.candidates[p.chosen]
        rejected_jump[s] = sum(x.reason == "joint_jump" for x in p.rejected)
        c = p.candidates[p.chosen]
        print(s, c.branch, c.gen_count, round(c.cost, 3))
    assert chosen["closest"].gen_count < gens.max()
    assert chosen["longest"].gen_count == gens.max()
    assert chosen["shortest"].gen_count == gens.max()
    full_costs = [c.cost for c in base.candidates if c.gen_count == gens.max()]
    assert chosen["shortest"].cost == pytest.approx(min(full_costs))
    starts = np.array([chosen[s].q for s in ("closest", "longest", "shortest")])
    assert np.linalg.norm(starts[:, None] - starts[None], axis=2)[np.triu_indices(3, 1)].min() > 0.1
    # the closest start's chain breaks: the waypoints after it are reported, not dropped
    assert rejected_jump["closest"] > rejected_jump["longest"]


def test_greedy_chain_breaks_at_the_threshold() -> None:
    # 1-D toy: joint 0 moves 0.1 per waypoint, then jumps 1.0
    M = 6
    q = np.full((M, 8, 6), np.nan)
    steps = np.array([0.0, 0.1, 0.2, 0.3, 1.3, 1.4])
    q[:, 0, :] = 0.0
    q[:, 0, 0] = steps
    free = np.zeros((M, 8), bool)
    free[:, 0] = True
    gen, cost, chain = greedy_chains(q, free, q[0, :1], 0.5)
    assert gen[0] == 4 and cost[0] == pytest.approx(0.3)
    assert chain.shape == (1, M, 6)
    assert np.allclose(chain[0, :4, 0], steps[:4]) and np.isnan(chain[0, 4:]).all()
    gen, _, _ = greedy_chains(
        q, free, q[0, :1], 0.5, new_segment=np.array([0, 0, 0, 0, 1, 0], bool)
    )
    assert gen[0] == 6  # the jump is a line transition, not held to L


def test_choose_start_rules() -> None:
    z = np.zeros(6)
    c = [
        StartCandidate(z + 0.1, 0, 5, 1.0),
        StartCandidate(z + 1.0, 1, 9, 3.0),
        StartCandidate(z + 2.0, 2, 9, 2.0),
    ]
    assert choose_start(c, "closest", z) == 0
    assert choose_start(c, "longest", z) == 1
    assert choose_start(c, "shortest", z) == 2
    with pytest.raises(PlanInputError, match="strategy must be one of closest, longest, shortest"):
        choose_start(c, "fastest", z)
