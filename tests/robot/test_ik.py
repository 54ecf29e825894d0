"""Analytic IK against FK, against the ur_analytic_ik package, the previous implementation,
the joint ranges, and at the edges."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from backend.core.transforms import make_T, so3_exp
from backend.robot import (
    UR10E,
    IKStatus,
    expand_wraps,
    fk,
    ik_flange,
    ik_tcp,
    load_tool_calibration,
    nearest_solution,
    wrap_to_pi,
)

angles = st.lists(st.floats(-np.pi, np.pi, allow_nan=False), min_size=6, max_size=6)
# configurations anywhere in the UR10e's ranges (elbow ±π, the other joints ±2π)
in_range = st.tuples(
    *(
        st.floats(float(lo), float(hi), allow_nan=False)
        for lo, hi in zip(UR10E.q_min, UR10E.q_max, strict=True)
    )
)


def _inside(q: np.ndarray) -> bool:
    """Every configuration (..., 6) lies within the UR10e's joint ranges (no tolerance)."""
    return bool(np.all((q >= UR10E.q_min) & (q <= UR10E.q_max)))


def _fk_error(T: np.ndarray, res) -> float:  # type: ignore[no-untyped-def]
    """Largest |FK(q) - T| entry over all valid solutions (0 if none)."""
    n = T.reshape(-1, 4, 4).shape[0]
    Ts = np.repeat(T.reshape(-1, 4, 4), 8, axis=0)[res.valid.reshape(-1)]
    qs = res.q.reshape(-1, 6)[res.valid.reshape(-1)]
    assert res.q.shape == (n, 8, 6)
    return float(np.abs(fk(qs) - Ts).max()) if len(qs) else 0.0


@settings(max_examples=300, deadline=None)
@given(angles)
def test_fk_of_every_solution_reproduces_reachable_pose(q: list[float]) -> None:
    q0 = np.array(q)
    T = fk(q0)[0]
    res = ik_flange(T)
    assert res.valid.any()
    assert _fk_error(T, res) < 1e-9
    assert np.all(np.abs(res.q[res.valid]) <= np.pi)
    assert np.all(np.isnan(res.q[~res.valid]))
    if res.status[0] == IKStatus.OK:
        # away from singularities (where solutions form a continuum) the configuration we
        # started from is one of the branches (mod 2π)
        diff = np.abs(wrap_to_pi(res.q[0] - q0)).max(axis=-1)
        assert np.nanmin(diff) < 1e-6


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(-1.5, 1.5), min_size=3, max_size=3),
    st.lists(st.floats(-np.pi, np.pi), min_size=3, max_size=3),
)
def test_fk_of_every_solution_reproduces_arbitrary_pose(p: list[float], w: list[float]) -> None:
    T = make_T(so3_exp(np.array(w)), np.array(p))
    res = ik_flange(T)
    assert _fk_error(T, res) < 1e-9
    assert (res.status[0] == IKStatus.UNREACHABLE) == (not res.valid.any())


def _random_poses(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    p = rng.uniform(-1.4, 1.4, (n, 3))
    R = so3_exp(rng.normal(size=(n, 3)) * 2.0)
    return make_T(R, p)


def test_solution_count_and_values_match_ur_analytic_ik() -> None:
    ur = pytest.importorskip("ur_analytic_ik")
    T = np.concatenate(
        [_random_poses(1500, 7), fk(np.random.default_rng(8).uniform(-3, 3, (500, 6)))]
    )
    res = ik_flange(T)
    counts = res.valid.sum(axis=1)
    theirs = [ur.ur10e.inverse_kinematics(np.ascontiguousarray(t)) for t in T]
    np.testing.assert_array_equal(counts, [len(s) for s in theirs])
    assert len(set(counts.tolist())) >= 4  # the sample covers 0, 2, 4, 6 and 8 solutions
    for k in range(0, len(T), 7):  # every one of theirs is one of ours (mod 2π)
        for qs in theirs[k]:
            d = np.abs(wrap_to_pi(res.q[k][res.valid[k]] - qs)).max(axis=1)
            assert d.min() < 1e-7


def test_generic_reachable_poses_are_ok_with_eight_branches() -> None:
    q = np.array([[0.3, -1.2, 1.4, -0.8, 1.1, 0.4], [2.0, -2.0, -1.0, 0.5, -1.0, -2.0]])
    res = ik_flange(fk(q))
    assert res.status.tolist() == [IKStatus.OK, IKStatus.OK]
    assert res.valid.sum(axis=1).tolist() == [8, 8]


def test_unreachable_poses_have_no_solutions() -> None:
    far = make_T(np.eye(3), [2.0, 0.0, 0.3])  # beyond reach
    inside = make_T(np.eye(3), [0.0, 0.0, 0.3 + UR10E.d[5]])  # wrist point on joint 1 axis
    inside[:3, :3] = np.diag([1.0, -1.0, -1.0])  # tool down, wrist centre at x=y=0
    res = ik_flange(np.stack([far, inside]))
    assert res.status.tolist() == [IKStatus.UNREACHABLE, IKStatus.UNREACHABLE]
    assert not res.valid.any()
    assert np.isnan(res.q).all()


def _shoulder_singular_q() -> np.ndarray:
    a2, a3, d5 = UR10E.a[1], UR10E.a[2], UR10E.d[4]
    th3 = 1.0
    # radial distance of the wrist point in the arm plane: a2 c2 + a3 c23 + d5 s234 = 0
    f = lambda th2: a2 * np.cos(th2) + a3 * np.cos(th2 + th3) + d5  # noqa: E731  (θ234 = π/2)
    th2 = brentq(f, -np.pi / 2 - 1.2, -np.pi / 2 + 0.3)
    return np.array([0.4, th2, th3, np.pi / 2 - th2 - th3, 0.9, 0.3])


@pytest.mark.parametrize(
    "q",
    [
        np.array([0.3, -1.0, 1.2, -0.7, 0.0, 0.5]),  # wrist: θ5 = 0
        np.array([0.3, -1.0, 1.2, -0.7, np.pi, 0.5]),  # wrist: θ5 = π
        np.array([0.3, -1.0, 0.0, -0.7, 1.0, 0.5]),  # elbow stretched: θ3 = 0
        _shoulder_singular_q(),  # shoulder
    ],
    ids=["wrist0", "wrist_pi", "elbow", "shoulder"],
)
def test_singular_poses_are_flagged_and_still_solved(q: np.ndarray) -> None:
    T = fk(q)[0]
    res = ik_flange(T)
    assert res.status[0] == IKStatus.SINGULAR
    assert res.singular[0].any()
    assert _fk_error(T, res) < 1e-9
    # a pose 0.05 rad away from the singular configuration is fine
    res_ok = ik_flange(fk(q + np.array([0, 0.05, 0.05, 0, 0.05, 0])))
    assert res_ok.status[0] == IKStatus.OK


def test_shoulder_singular_helper_is_singular() -> None:
    q = _shoulder_singular_q()
    p05 = fk(q)[0] @ np.array([0, 0, -UR10E.d[5], 1])
    assert np.hypot(p05[0], p05[1]) == pytest.approx(UR10E.d[3], abs=1e-12)


def test_batch_equals_single_pose_calls() -> None:
    T = _random_poses(50, 3)
    batch = ik_flange(T)
    for k in range(50):
        single = ik_flange(T[k])
        np.testing.assert_array_equal(single.valid[0], batch.valid[k])
        np.testing.assert_allclose(single.q[0], batch.q[k], equal_nan=True)
        assert single.status[0] == batch.status[k]


def test_ik_tcp_solves_tool_poses() -> None:
    cal = load_tool_calibration("cw_probe")
    q = np.random.default_rng(4).uniform(-3, 3, (20, 6))
    T_tcp = fk(q) @ cal.T_flange_tcp
    res = ik_tcp(T_tcp, "cw_probe")
    assert res.valid.sum(axis=1).min() >= 1
    qs = res.q[res.valid]
    Ts = np.repeat(T_tcp, 8, axis=0)[res.valid.reshape(-1)]
    np.testing.assert_allclose(fk(qs) @ cal.T_flange_tcp, Ts, atol=1e-9)


def test_ur10e_joint_ranges_are_urs() -> None:
    # ur_description config/ur10e/joint_limits.yaml
    np.testing.assert_array_equal(
        UR10E.q_max, [2 * np.pi, 2 * np.pi, np.pi, 2 * np.pi, 2 * np.pi, 2 * np.pi]
    )
    np.testing.assert_array_equal(UR10E.q_min, -UR10E.q_max)


def test_expand_wraps_enumerates_all_equivalents_within_limits() -> None:
    q = np.array([[0.5, -0.5, 0.0, np.pi, -np.pi + 0.1, 2.0], [np.nan] * 6])
    out, src = expand_wraps(q, return_index=True)
    assert out.shape == (2**5, 6)  # the elbow (±π) has one wrap, joint 4 at π two, others two
    assert np.all(src == 0)
    np.testing.assert_allclose(out[0], q[0])
    assert np.all(np.abs(out) <= 2 * np.pi + 1e-12)
    assert np.all(out[:, 2] == 0.0)
    assert len(np.unique(np.round(out, 9), axis=0)) == len(out)
    np.testing.assert_allclose(fk(out), np.repeat(fk(q[0]), len(out), axis=0), atol=1e-12)


def test_expand_wraps_never_wraps_the_elbow_out_of_range() -> None:
    q = np.array([[0.0, 0.0, 3.0, 0.0, 0.0, 0.0], [0.0, 0.0, -3.0, 0.0, 0.0, 0.0]])
    out, src = expand_wraps(q, return_index=True)
    # the wraps 3 - 2π = -3.28 and -3 + 2π = 3.28 lie outside the elbow's ±π
    np.testing.assert_array_equal(out[:, 2], np.where(src == 0, 3.0, -3.0))
    assert len(out) == 2 * 3**5  # the five joints at 0 have three wraps each
    assert np.all(np.abs(out[:, 2]) <= np.pi) and _inside(out)
    # an elbow outside ±π (from elsewhere) comes back inside, wrapped by 2π
    out = expand_wraps(np.array([[0.0, 0.0, 4.0, 0.0, 0.0, 0.0]]))
    np.testing.assert_allclose(out[:, 2], 4.0 - 2 * np.pi)
    assert _inside(out)


@settings(max_examples=300, deadline=None)
@given(in_range, in_range)
def test_no_returned_nearest_or_expanded_configuration_leaves_the_ranges(
    q: tuple[float, ...], ref: tuple[float, ...]
) -> None:
    q0 = np.array(q)
    T = fk(q0)[0]
    res = ik_flange(T)
    assert res.valid.any() and _inside(res.q[res.valid])
    assert _fk_error(T, res) < 1e-9
    best = nearest_solution(res.q, np.array(ref))
    assert np.all(np.isfinite(best)) and _inside(best)
    np.testing.assert_allclose(fk(best)[0], T, atol=1e-9)
    wraps = expand_wraps(res.q[0])
    assert len(wraps) >= res.valid.sum() and _inside(wraps)
    np.testing.assert_allclose(fk(wraps), np.repeat(T[None], len(wraps), axis=0), atol=1e-9)
    if res.status[0] == IKStatus.OK:
        # the configuration the pose came from is one of the wraps (it is in range)
        assert np.abs(wraps - q0).max(axis=1).min() < 1e-6


@settings(max_examples=100, deadline=None)
@given(in_range)
def test_nearest_solution_of_a_configuration_is_itself(q: tuple[float, ...]) -> None:
    q0 = np.array(q)
    res = ik_flange(fk(q0))
    if res.status[0] == IKStatus.OK:
        np.testing.assert_allclose(nearest_solution(res.q, q0)[0], q0, atol=1e-6)


def test_nearest_solution_matches_brute_force() -> None:
    rng = np.random.default_rng(11)
    res = ik_flange(fk(rng.uniform(-3, 3, (40, 6))))
    q_ref = rng.uniform(-2 * np.pi, 2 * np.pi, (40, 6))
    best = nearest_solution(res.q, q_ref)
    assert best.shape == (40, 6)
    for k in range(40):
        cands = expand_wraps(res.q[k])
        brute = cands[np.argmin(((cands - q_ref[k]) ** 2).sum(axis=1))]
        np.testing.assert_allclose(best[k], brute, atol=1e-12)


def test_nearest_solution_keeps_the_elbow_in_range() -> None:
    # an elbow near -π seen from a reference near +π: the wrap toward it would leave ±π
    q = np.array([0.2, -1.0, -3.0, -1.0, 1.0, 0.3])
    res = ik_flange(fk(q))
    best = nearest_solution(res.q, np.array([0.2, -1.0, 3.1, -1.0, 1.0, 0.3]))
    assert _inside(best) and abs(best[0, 2]) <= np.pi
    np.testing.assert_allclose(fk(best), fk(q), atol=1e-9)


def test_nearest_solution_of_unreachable_pose_is_nan() -> None:
    res = ik_flange(make_T(np.eye(3), [3.0, 0, 0]))
    assert np.isnan(nearest_solution(res.q, np.zeros(6))).all()


def test_matches_the_previous_implementation() -> None:
    # bench/ik.py keeps the previous ik_flange as its reference; the present one gives the
    # same branches, flags and statuses, and the same angles up to rounding
    from bench.ik import compare, reference_ik_flange

    T_any = _random_poses(20_000, 21)
    a = compare(ik_flange(T_any), reference_ik_flange(T_any))
    assert a["flags_equal"]
    assert a["max_abs_diff"] < 1e-12  # measured 5e-13
    T = fk(np.random.default_rng(22).uniform(UR10E.q_min, UR10E.q_max, (20_000, 6)))
    a = compare(ik_flange(T), reference_ik_flange(T))
    assert a["flags_equal"]
    # near the elbow/wrist singularities rounding is amplified by 1/|sin θ|, in both
    assert a["max_diff_times_sin3_sin5"] < 2e-14  # measured 3e-15
    assert a["max_abs_diff_conditioned"] < 2e-11


def test_large_batch_with_singular_poses_equals_single_pose_calls() -> None:
    # blocks above the small-array size take the fast arctangent; exact wrist singularities,
    # angles of exactly ±π and unreachable poses inside a large batch
    rng = np.random.default_rng(5)
    q = rng.uniform(-3, 3, (3000, 6))
    q[::7, 4] = 0.0  # wrist exactly singular
    q[1::7, 4] = np.pi
    q[2::7, 2] = np.pi  # elbow folded
    q[3::7, 0] = np.pi
    q[4::7, 5] = -np.pi
    T = np.concatenate([fk(q), _random_poses(1000, 6)])
    batch = ik_flange(T)
    assert np.all(batch.q[batch.valid] > -np.pi) and np.all(batch.q[batch.valid] <= np.pi)
    assert _fk_error(T, batch) < 1e-9
    for k in range(0, len(T), 13):
        single = ik_flange(T[k])
        np.testing.assert_array_equal(single.valid[0], batch.valid[k])
        np.testing.assert_array_equal(single.singular[0], batch.singular[k])
        assert single.status[0] == batch.status[k]
        d = np.abs(wrap_to_pi(single.q[0] - batch.q[k]))[single.valid[0]]
        assert d.size == 0 or d.max() < 1e-9
