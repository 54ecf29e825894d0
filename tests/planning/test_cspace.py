"""Alg. 3 on the synthetic hull: IK sets, chains, start strategies, rejections."""

from __future__ import annotations

import numpy as np
import pytest

from backend.planning.chains import StartCandidate, choose_start, greedy_chains
from backend.planning.collision import CollisionChecker
from backend.planning.cspace import preplan
from backend.planning.errors import PlanInputError
from backend.planning.raster import raster_path
from backend.robot import UR10E, RobotModel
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
    assert np.all(plan.joint_path >= UR10E.q_min - 1e-9)
    assert np.all(plan.joint_path <= UR10E.q_max + 1e-9)
    assert len(plan.chains) == 1  # one chain over the open hull: no reconfiguration
    assert all(t.kind == "line" for t in plan.transfers)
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


def test_three_strategies_choose_their_starts(blocked) -> None:  # type: ignore[no-untyped-def]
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
    plans = {}
    for s in ("closest", "longest", "shortest"):
        p = preplan(
            r.T_base_tcp, ch, segment=r.segment, q_current=q_now, strategy=s, jump_threshold=L
        )
        chosen[s], plans[s] = p.candidates[p.chosen], p
        c = p.candidates[p.chosen]
        print(s, c.branch, c.gen_count, round(c.cost, 3), "chains", len(p.chains))
    full = [c for c in base.candidates if c.gen_count == gens.max()]
    assert np.allclose(chosen["closest"].q, q_now)
    assert chosen["closest"].gen_count < gens.max()
    assert chosen["longest"].gen_count == gens.max()
    d_full = min(np.linalg.norm(c.q - q_now) for c in full)
    assert np.linalg.norm(chosen["longest"].q - q_now) == pytest.approx(d_full)
    assert chosen["shortest"].gen_count == gens.max()
    assert chosen["shortest"].cost == pytest.approx(min(c.cost for c in full))
    # the closest start's chain breaks, and the plan goes on past the break: a
    # reconfiguration transfer and a second chain, not rejected waypoints
    pc = plans["closest"]
    assert len(pc.chains) >= 2
    assert any(t.kind == "reconfiguration" for t in pc.transfers)
    assert pc.waypoint_index.size == plans["longest"].waypoint_index.size
    assert not any(x.reason == "no_transfer" for x in pc.rejected)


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
    gen, _, _ = greedy_chains(q, free, q[0, :1], 0.5, held=np.array([1, 1, 1, 1, 0, 1], bool))
    assert gen[0] == 6  # the jump is made in the air (a transfer), not held to L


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


def _reference_greedy(q: np.ndarray, free: np.ndarray, start: np.ndarray, L: float) -> int:
    """Alg. 3's greedy chain written plainly: per step the free branch whose per-joint
    wrapped difference is smallest; the chain breaks at a step longer than L."""
    cur, gen = start.copy(), 1
    for p in range(1, q.shape[0]):
        best, best_d = None, np.inf
        for j in np.nonzero(free[p])[0]:
            w = q[p, j] - cur
            w -= 2 * np.pi * np.round(w / (2 * np.pi))
            d = float(np.linalg.norm(w))
            if d < best_d:
                best, best_d = cur + w, d
        if best is None or best_d > L:
            break
        cur, gen = best, gen + 1
    return gen


def test_greedy_chains_match_the_plain_algorithm() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        M = 40
        base = rng.uniform(-2.5, 2.5, (8, 6))
        walk = np.cumsum(rng.normal(0, 0.06, (M, 8, 6)), axis=0)
        q = (base[None] + walk + np.pi) % (2 * np.pi) - np.pi  # canonical, wrapped
        free = rng.random((M, 8)) < 0.8
        free[:, 0] |= ~free.any(axis=1)
        starts_b = np.nonzero(free[0])[0]
        starts = q[0, starts_b]
        gen, cost, paths = greedy_chains(q, free, starts, 0.4)
        for k in range(starts.shape[0]):
            assert gen[k] == _reference_greedy(q, free, starts[k], 0.4)
            chain = paths[k, : gen[k]]
            steps = np.linalg.norm(np.diff(chain, axis=0), axis=1)
            assert np.all(steps <= 0.4 + 1e-12)
            assert cost[k] == pytest.approx(steps.sum())
            # every configuration is one of its waypoint's free branches (mod 2π)
            for p in range(gen[k]):
                w = q[p][free[p]] - chain[p]
                w -= 2 * np.pi * np.round(w / (2 * np.pi))
                assert np.min(np.max(np.abs(w), axis=1)) < 1e-9


def test_greedy_chain_breaks_where_the_elbow_would_leave_its_range() -> None:
    # the elbow passes ±π (wrapped, a tiny step): a UR10e cannot, the chain breaks there
    M = 5
    q = np.full((M, 8, 6), np.nan)
    q[:, 0] = 0.0
    q[:, 0, 2] = [3.0, 3.08, 3.13, -3.13, -3.08]
    free = np.zeros((M, 8), bool)
    free[:, 0] = True
    gen, _, paths = greedy_chains(q, free, q[0, :1], 0.5)
    assert gen[0] == 3
    assert np.all(np.abs(paths[0, :3, 2]) <= np.pi)


def test_transfers_are_free_and_join_the_lifted_configurations(blocked) -> None:  # type: ignore[no-untyped-def]
    from backend.planning.motion import densify

    case, r, ch = blocked
    plan = preplan(r.T_base_tcp, ch, segment=r.segment, q_current=case.capture.joint_positions)
    assert plan.transfers
    model = RobotModel("cw_probe")
    for t in plan.transfers:
        for q, k in ((t.path[0], t.before - 1), (t.path[-1], t.before)):
            T_up = plan.tool_poses[k].copy()
            T_up[:3, 3] -= t.standoff_m * T_up[:3, 2]
            assert np.allclose(model.frame_pose(q, "tcp"), T_up, atol=1e-6)
        states, _, _ = densify(t.path, 0.005)
        assert ch.free(states).all()
        assert np.all(np.diff(t.times) >= 0) and t.duration_s > 0
    # the chains hold every kept waypoint exactly once, in order
    firsts = [c.first for c in plan.chains]
    assert firsts[0] == 0 and firsts == sorted(firsts)
    assert sum(c.count for c in plan.chains) == plan.waypoint_index.size
