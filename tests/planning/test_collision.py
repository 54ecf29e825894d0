"""The batched pre-check against exact FCL geometry on the synthetic hull (SPEC §5.4)."""

from __future__ import annotations

import numpy as np
import pytest

from backend.core.transforms import invert_T, make_T, so3_exp
from backend.planning import CollisionChecker, FclRobot, fcl_mesh, segment_distance
from backend.planning.raster import raster_path
from backend.robot import ik_flange, load_tool_calibration
from tests.planning.conftest import HullCase


@pytest.fixture(scope="module")
def checker(hull_case: HullCase) -> CollisionChecker:
    return CollisionChecker(hull_case.cloud.points, margin_m=0.01)


def near_part_configs(hull_case: HullCase, n: int, seed: int) -> np.ndarray:
    """Configurations with the tool near the surface: waypoint poses moved along and
    tilted about the normal, all IK branches, plus joint-space jitter."""
    rng = np.random.default_rng(seed)
    r = raster_path(hull_case.cloud, hull_case.roi.mask(1280, 720), spacing_m=0.05, step_m=0.05)
    cal = load_tool_calibration("cw_probe")
    out = []
    while sum(len(x) for x in out) < n:
        k = rng.integers(0, len(r), 256)
        T = r.T_base_tcp[k].copy()
        tilt = so3_exp(rng.normal(0, 0.35, (k.size, 3)))
        off = rng.uniform(-0.12, 0.25, k.size)
        T[:, :3, :3] = T[:, :3, :3] @ tilt
        T[:, :3, 3] -= off[:, None] * T[:, :3, 2]
        ik = ik_flange(T @ invert_T(cal.T_flange_tcp))
        q = ik.q[ik.valid]
        q = q + rng.normal(0, 0.08, q.shape) * (rng.random((len(q), 1)) < 0.5)
        out.append(q)
    return np.concatenate(out)[:n]


def truth_env(hull_case: HullCase) -> list:  # type: ignore[type-arg]
    return [fcl_mesh(V, F) for V, F in hull_case.synthetic.visible_meshes()]


def compare(checker: CollisionChecker, hull_case: HullCase, q: np.ndarray) -> dict[str, float]:
    flagged = checker.check(q).collides
    robot = FclRobot()
    env = truth_env(hull_case)
    m = robot.model
    pairs = m.self_pairs
    truth = np.zeros(len(q), dtype=bool)
    import fcl

    for i, qi in enumerate(q):
        robot.set_configuration(qi)
        hit = robot.collides(env)
        if not hit:
            for a, b in pairs:
                if fcl.collide(
                    robot.objects[a],
                    robot.objects[b],
                    fcl.CollisionRequest(),
                    fcl.CollisionResult(),
                ):
                    hit = True
                    break
        truth[i] = hit
    missed = truth & ~flagged
    return {
        "n": len(q),
        "true_collisions": int(truth.sum()),
        "missed": int(missed.sum()),
        "false_positives": int((flagged & ~truth).sum()),
        "flagged": int(flagged.sum()),
    }


def test_no_missed_collision_on_sampled_configurations(
    checker: CollisionChecker, hull_case: HullCase
) -> None:
    q = near_part_configs(hull_case, 600, seed=1)
    res = compare(checker, hull_case, q)
    print(res)
    assert res["true_collisions"] > 50  # the sample does probe the part
    assert res["missed"] == 0
    assert res["flagged"] < len(q)  # and it is not "everything collides"


@pytest.mark.slow
def test_no_missed_collision_on_10000_configurations(
    checker: CollisionChecker, hull_case: HullCase
) -> None:
    q = near_part_configs(hull_case, 10_000, seed=2)
    res = compare(checker, hull_case, q)
    print(res)
    assert res["missed"] == 0
    assert res["false_positives"] < 0.5 * (len(q) - res["true_collisions"])


def test_patch_is_left_out_only_for_tool_bodies(
    checker: CollisionChecker, hull_case: HullCase
) -> None:
    r = raster_path(hull_case.cloud, hull_case.roi.mask(1280, 720), spacing_m=0.1, step_m=0.1)
    cal = checker.tool
    Tf = r.T_base_tcp @ invert_T(cal.T_flange_tcp)
    with_patch = checker.check_tool(Tf, patch_centers=r.points).collides
    without = checker.check_tool(Tf).collides
    assert without.all()  # the probe body sits on the surface at every waypoint
    assert with_patch.mean() < 0.1
    # pushed 45 mm into the part the laser bodies (40 mm off-axis, 30 mm above the face)
    # enter the surface outside the patch: a collision even with the patch left out
    Tin = r.T_base_tcp @ make_T(np.eye(3), [0, 0, 0.045])
    deep = checker.check_tool(Tin @ invert_T(cal.T_flange_tcp), patch_centers=r.points).collides
    assert deep.mean() > 0.9


def test_self_collision_of_a_folded_arm(checker: CollisionChecker) -> None:
    folded = np.array([[0.0, -1.57, 2.9, -1.2, 1.57, 0.0]])  # forearm folded onto upper arm
    home = np.array([[0.0, -1.57, 1.57, -1.57, -1.57, 0.0]])
    assert checker.check(folded).collides[0]
    assert checker.check(folded).self_collision[0]
    assert not checker.check(home, tool_env=False).collides[0]


def test_segment_distance_matches_brute_force() -> None:
    rng = np.random.default_rng(3)
    p0, p1, q0, q1 = (rng.normal(size=(200, 3)) for _ in range(4))
    t = np.linspace(0, 1, 401)
    P = p0[:, None] + t[None, :, None] * (p1 - p0)[:, None]
    Q = q0[:, None] + t[None, :, None] * (q1 - q0)[:, None]
    brute = np.linalg.norm(P[:, :, None] - Q[:, None, :], axis=-1).min(axis=(1, 2))
    d = segment_distance(p0, p1, q0, q1)
    assert np.all(d <= brute + 1e-12)
    assert np.allclose(d, brute, atol=5e-3)
