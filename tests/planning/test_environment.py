"""The unseen-space policy (backend.planning.environment), known-free space
(backend.planning.knownfree) and the cell description (backend.planning.cell).

Synthetic views: a flat wall seen head-on, a floor seen from above, a small post that
hides the robot's shoulder; the hull capture of tests/planning/conftest.py end to end.
Exact references: capsule distances of the arm at the rasterised states
(``geometry.frame_poses``, ``point_primitive_distance``), FCL distances to a fixture.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from numpy.typing import NDArray

from backend.perception.cloud import PixelCloud, backproject
from backend.perception.roi import Roi
from backend.planning.cell import (
    BoxShape,
    CellDescription,
    CylinderShape,
    Platform,
    TableTop,
    load_cell,
)
from backend.planning.environment import environment_checker, seen_floor, unseen_space
from backend.planning.errors import PlanInputError
from backend.planning.geometry import (
    Primitive,
    build_sphere_model,
    frame_poses,
    point_primitive_distance,
    primitives,
)
from backend.planning.knownfree import KnownFree, sample_path
from backend.robot import UR10E, load_tool_calibration
from tests.planning.conftest import HullCase, roi_on_surface

F64 = NDArray[np.float64]
ROOT = Path(__file__).resolve().parents[2]
TOOL = load_tool_calibration("cw_probe")
W, H = 160, 120
K = np.array([[150.0, 0.0, 80.0], [0.0, 150.0, 60.0], [0.0, 0.0, 1.0]])
HOME = np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0])
PATH = np.array([HOME, [0.6, -1.2, 1.3, -1.8, -1.57, 0.3], [1.0, -1.0, 1.6, -2.0, -1.2, 0.5]])
"""A joint polyline to a capture configuration [rad] (its last row)."""


def camera(eye: tuple[float, float, float], x_opt: F64, z_opt: F64) -> F64:
    """Camera pose (4, 4) at ``eye`` [m] with optical axes x and z (base frame)."""
    T = np.eye(4)
    T[:3, 0], T[:3, 2] = x_opt, z_opt
    T[:3, 1] = np.cross(z_opt, x_opt)
    T[:3, 3] = eye
    return T


def rays(T: F64) -> F64:
    """(H, W, 3) base-frame directions of the pixels' rays, optical depth 1."""
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    d = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones((H, W))], axis=-1)
    return np.asarray(d @ T[:3, :3].T)


def wall_cloud() -> PixelCloud:
    """A wall x = 1.5 m seen head-on from (0.5, 0, 0.5) (depth 1 m everywhere: it covers
    y ±0.53 m, z 0.1 … 0.9 m); nothing of it lies below the mounting plane."""
    T = camera((0.5, 0.0, 0.5), np.array([0.0, -1.0, 0.0]), np.array([1.0, 0.0, 0.0]))
    return backproject(np.ones((H, W)), K, T)


def arm_spheres(q: F64) -> tuple[F64, F64, NDArray[np.int64]]:
    """Cover-sphere centres (S, 3) [m], radii (S,) [m] and frames (S,) of the arm and tool
    at configuration q (6,) [rad]."""
    m = build_sphere_model(TOOL, UR10E)
    F = frame_poses(q[None], UR10E)[0]
    c = np.einsum("sij,sj->si", F[m.frame, :3, :3], m.center_local) + F[m.frame, :3, 3]
    return c, m.radius, m.frame


# -- known free ----------------------------------------------------------------------------


def test_sample_path_bounds_the_step_and_keeps_the_vertices() -> None:
    S = sample_path(PATH, 0.02)
    assert np.abs(np.diff(S, axis=0)).max() <= 0.02 + 1e-12
    for q in PATH:
        assert np.min(np.abs(S - q).max(axis=1)) < 1e-12
    # every state lies on the polyline: between two consecutive vertices, in order
    assert np.allclose(S[0], PATH[0]) and np.allclose(S[-1], PATH[-1])
    assert len(S) == int(np.ceil(np.abs(np.diff(PATH, axis=0)).max(axis=1) / 0.02).sum()) + 1


def capsule_distance(caps: list[Primitive], F: F64, x: F64) -> F64:
    """(N,) signed distance [m] from points x (N, 3) to the union of the capsules at the
    states of frame poses F (K, 8, 4, 4) (negative inside)."""
    best = np.full(x.shape[0], np.inf)
    for p in caps:
        for Tk in F[:, p.frame]:
            best = np.minimum(best, point_primitive_distance(p, Tk, x))
    return best


def balls_about_capsules(
    rng: np.random.Generator, caps: list[Primitive], F: F64, n: int
) -> tuple[F64, F64, F64]:
    """Ball centres (n, 3) [m] about random capsules at random states, radii (n,) [m] and
    each centre's distance from its capsule's axis minus the capsule's radius (n,) [m]."""
    k = rng.integers(0, F.shape[0], n)
    ci = rng.integers(0, len(caps), n)
    c, d_ax = np.empty((n, 3)), np.empty(n)
    for i in range(n):
        p = caps[ci[i]]
        a = rng.uniform(0, 2 * np.pi)
        rr = rng.uniform(0.0, 1.3 * p.radius)
        local = np.array(
            [rr * np.cos(a), rr * np.sin(a), rng.uniform(-p.half_length, p.half_length), 1.0]
        )
        c[i] = (F[k[i], p.frame] @ p.T_frame_prim @ local)[:3]
        d_ax[i] = rr - p.radius
    return c, rng.uniform(0.002, 0.04, n), d_ax


def ball_points(rng: np.random.Generator, c: F64, r: F64, m: int = 120) -> F64:
    """(n·(m + 1), 3) points of balls: their centres, surface and inside."""
    s = rng.normal(size=(len(c), m, 3))
    s /= np.linalg.norm(s, axis=2, keepdims=True)
    s[:, m // 2 :] *= rng.random((len(c), m - m // 2, 1)) ** (1 / 3)
    pts = np.concatenate([c[:, None], c[:, None] + r[:, None, None] * s], axis=1)
    return pts.reshape(-1, 3)


def test_known_free_lies_inside_the_swept_capsules() -> None:
    """Balls reported known free lie inside the arm's capsules at the rasterised states;
    balls deep inside a capsule at a state are reported (a good share of them)."""
    kf = KnownFree.build(path=PATH, tool=TOOL)
    S = sample_path(PATH, 0.02)
    F = frame_poses(S, UR10E)
    caps = [p for p in primitives(TOOL, UR10E) if p.kind == "capsule"]
    rng = np.random.default_rng(0)
    c, r, d_ax = balls_about_capsules(rng, caps, F, 3000)
    free = kf.contains(c, r)
    assert free.sum() > 300 and (~free).sum() > 300
    d = capsule_distance(caps, F, ball_points(rng, c[free], r[free])).reshape(free.sum(), -1)
    worst = float(d.max())
    print(f"known free: {free.sum()} of {len(c)} balls, deepest-outside point {worst:+.4f} m")
    # known free exceeds the swept capsules by the checker's cover spheres' overshoot
    # past them and SPHERE_TOL_M at most (the robot's own spheres must fit, knownfree.py)
    from backend.planning.knownfree import SPHERE_TOL_M

    model = build_sphere_model(TOOL, UR10E)
    arm = np.nonzero(~model.contact & (model.frame > 0) & (model.frame < 7))[0]
    excess = 0.0
    for k, p in enumerate(model.primitives):
        if p.kind != "capsule" or p.is_tool:
            continue
        sph = arm[model.prim[arm] == k]
        if sph.size == 0:  # the base: never tested against the policy
            continue
        loc = model.center_local[sph] - p.T_frame_prim[:3, 3]
        a = p.T_frame_prim[:3, 2]
        t = np.clip(loc @ a, -p.half_length, p.half_length)
        reach = np.linalg.norm(loc - t[:, None] * a, axis=1) + model.radius[sph] - p.radius
        excess = max(excess, float(reach.max()))
    excess += SPHERE_TOL_M
    print(f"allowed excess over the capsules {excess:.4f} m")
    assert worst <= excess + 1e-9, "a ball reported known free reaches too far out"
    # the reference can fail: many of the balls not reported stick out of every capsule
    d_rest = capsule_distance(caps, F, c[~free] + r[~free, None] * np.array([0.0, 0.0, 1.0]))
    assert (d_rest > 0).sum() > 200  # measured 278 of 602
    inside = d_ax + r <= 0.0
    deep = d_ax + r <= -0.04
    share, share_deep = float(free[inside].mean()), float(free[deep].mean())
    print(f"inside a capsule: {share:.1%} reported; ≥ 4 cm inside: {share_deep:.1%}")
    assert deep.sum() > 100
    assert share > 0.97  # measured 98.1 %
    assert share_deep > 0.99  # measured 100 %
    # far from the path nothing is known free
    assert not kf.contains(np.array([2.0, 2.0, 2.0]), 0.0)
    assert KnownFree.build(path=None, tool=TOOL).empty


def test_declared_free_zones_are_exact() -> None:
    cell = CellDescription(
        free_zones=[
            BoxShape(center=(1.0, 0.0, 0.5), size=(0.4, 0.2, 0.6), rpy=(0.0, 0.0, np.pi / 2)),
            CylinderShape(center=(-1.0, 0.0, 0.5), radius=0.2, height=0.4),
        ]
    )
    kf = KnownFree.build(
        path=None, tool=TOOL, boxes=cell.boxes("free_zones"), cylinders=cell.cylinders("free_zones")
    )
    # the box turned 90° about z: 0.2 m along x, 0.4 m along y
    assert kf.contains(np.array([1.0, 0.15, 0.5]), 0.049)
    assert not kf.contains(np.array([1.0, 0.15, 0.5]), 0.051)
    assert not kf.contains(np.array([1.15, 0.0, 0.5]), 0.0)
    assert kf.contains(np.array([-1.0, 0.1, 0.65]), 0.049)
    assert not kf.contains(np.array([-1.0, 0.1, 0.65]), 0.051)


# -- the policy on a wall seen head-on ----------------------------------------------------


def policy(cell: CellDescription, cloud: PixelCloud | None = None, path: F64 | None = None) -> Any:
    return unseen_space(
        wall_cloud() if cloud is None else cloud,
        known_free_path=path,
        cell=cell,
        tool=TOOL,
        margin_m=0.01,
    )


BEHIND = np.array([1.7, 0.0, 0.5])
"""A point behind the wall (in its shadow) [m]."""
IN_FRONT = np.array([1.0, 0.0, 0.5])
"""A point between the camera and the wall [m]."""
OUT_OF_VIEW = np.array([1.0, 1.2, 0.5])
"""A point beside the camera's view, far from the continuation band [m]."""


def test_shadow_free_zone_and_fixture_precedence() -> None:
    """Behind the wall is occupied; a declared free zone frees it; a fixture inside the
    free zone is occupied all the same (with the margin), seen or not."""
    assert policy(CellDescription()).hits(BEHIND, 0.05)
    assert not policy(CellDescription()).hits(IN_FRONT, 0.05)
    zone = BoxShape(center=(1.8, 0.0, 0.5), size=(0.5, 0.6, 0.6))
    fixture = BoxShape(center=(1.8, 0.0, 0.5), size=(0.1, 0.1, 0.1))
    freed = policy(CellDescription(free_zones=[zone]))
    assert not freed.hits(BEHIND, 0.05)
    both = policy(CellDescription(free_zones=[zone], fixtures=[fixture]))
    assert both.hits(np.array([1.8, 0.0, 0.5]), 0.01)  # inside the fixture
    # the fixture's margin (10 mm): a ball 5 mm from its face hits, one 15 mm off does not
    assert both.hits(np.array([1.8, 0.07, 0.5]), 0.015)
    assert not both.hits(np.array([1.8, 0.09, 0.5]), 0.025)
    # a fixture in seen free space (in front of the wall) and out of view
    seen = policy(
        CellDescription(
            fixtures=[
                CylinderShape(center=(1.0, 0.0, 0.5), radius=0.05, height=0.2),
                TableTop(top_z=0.3, center_xy=(1.0, 1.2), size_xy=(0.4, 0.4)),
            ]
        )
    )
    assert seen.hits(IN_FRONT + np.array([0.0, 0.07, 0.0]), 0.015)
    assert not seen.hits(IN_FRONT + np.array([0.0, 0.09, 0.0]), 0.025)
    assert not seen.clear(IN_FRONT + np.array([0.0, 0.07, 0.0]), 0.015, 0.01)
    assert seen.clear(IN_FRONT + np.array([0.0, 0.09, 0.0]), 0.025, 0.01)
    assert seen.hits(OUT_OF_VIEW + np.array([0.0, 0.0, -0.2]), 0.01)  # in the table top
    assert not seen.hits(OUT_OF_VIEW, 0.05)  # above it (the top is at 0.3 m)


def test_unseen_occupied_makes_out_of_view_space_occupied() -> None:
    free = policy(CellDescription())
    occupied = policy(CellDescription(unseen="occupied"))
    assert not free.hits(OUT_OF_VIEW, 0.05)
    assert occupied.hits(OUT_OF_VIEW, 0.05)
    assert not occupied.hits(IN_FRONT, 0.05)  # seen free
    # a ball partly out of view: the side of the view near the camera is 0.27 m wide
    edge = np.array([1.0, 0.25, 0.5])
    assert not free.hits(edge, 0.05) and occupied.hits(edge, 0.05)
    # a declared free zone frees out-of-view space again
    zone = CylinderShape(center=(1.0, 1.2, 0.5), radius=0.2, height=0.4)
    assert not policy(CellDescription(unseen="occupied", free_zones=[zone])).hits(OUT_OF_VIEW, 0.05)
    # below the mounting plane only what the camera saw: out of view below it is occupied
    below = policy(CellDescription(below_mount="seen_only"))
    assert below.hits(OUT_OF_VIEW - np.array([0.0, 0.0, 0.6]), 0.05)
    assert not below.hits(OUT_OF_VIEW, 0.05)
    assert below.hits(OUT_OF_VIEW - np.array([0.0, 0.0, 0.47]), 0.05)  # reaching 2 cm below it


def test_cell_floor_and_continuation_settings_reach_the_policy() -> None:
    low = OUT_OF_VIEW - np.array([0.0, 0.0, 0.9])  # z = −0.4 m
    assert not policy(CellDescription()).hits(low, 0.05)  # no floor seen on the wall
    assert policy(CellDescription(floor_z_m=-0.3)).hits(low, 0.05)
    # past the wall's right edge (y < −0.53 m) within the band (23 px of 45), behind its
    # depth (1.1 m of 1 m)
    eye = np.array([0.5, 0.0, 0.5])
    past = np.array([1.6, -0.75, 0.5])
    assert policy(CellDescription()).hits(past, 0.02)
    assert not policy(CellDescription(continuation_m=0.0)).hits(past, 0.02)
    # a shell of 0.15 m: the same ray at 1.65 m depth is deeper than the shell
    shell = policy(CellDescription(continuation_shell_m=0.15))
    deep = eye + 1.5 * (past - eye)
    assert shell.hits(past, 0.02) and not shell.hits(deep, 0.02)
    assert policy(CellDescription()).hits(deep, 0.02)


def test_out_of_view_arm_is_free_by_default() -> None:
    """Rule 5's default: an arm entirely out of the camera's view, nothing known free."""
    c, r, _ = arm_spheres(HOME)
    assert not policy(CellDescription()).hits(c, r).any()
    checker = environment_checker(
        wall_cloud(), known_free_path=None, cell=None, tool=TOOL, robot=UR10E, margin_m=0.01
    )
    assert checker.free(HOME[None])[0]


def test_out_of_view_arm_collides_when_unseen_is_occupied_no_known_free() -> None:
    """The checker applies rule 5: with ``unseen="occupied"`` and nothing known free, an
    arm entirely out of the camera's view collides (the policy holds every body occupied)."""
    c, r, _ = arm_spheres(HOME)
    occupied = CellDescription(unseen="occupied")
    assert policy(occupied).hits(c, r).all()
    checker = environment_checker(
        wall_cloud(), known_free_path=None, cell=occupied, tool=TOOL, robot=UR10E, margin_m=0.01
    )
    assert not checker.free(HOME[None])[0]


def test_the_capture_configuration_is_free_when_unseen_is_occupied() -> None:
    """Rule 6 in the checker: the arm at the configuration it was captured in (its way
    there known free) is free even where the policy holds everything unseen occupied."""
    q = HOME
    checker = environment_checker(
        wall_cloud(),
        known_free_path=q[None],
        cell=CellDescription(unseen="occupied"),
        tool=TOOL,
        robot=UR10E,
        margin_m=0.01,
    )
    assert checker.free(q[None])[0]


def test_checker_sees_a_fixture_around_the_forearm() -> None:
    q = HOME
    F = frame_poses(q[None], UR10E)[0]
    mid = 0.5 * (F[3, :3, 3] + F[4, :3, 3])  # between the elbow and wrist 1: the forearm
    box = BoxShape(center=tuple(mid + np.array([0.0, 0.0, 0.2])), size=(0.3, 0.3, 0.2))
    args: dict[str, Any] = {"known_free_path": q[None], "tool": TOOL, "robot": UR10E}
    clear = environment_checker(wall_cloud(), cell=None, margin_m=0.01, **args)
    assert not clear.check(q[None]).collides[0]
    # the box's bottom face 0.1 m above the forearm's axis: 48 mm above its surface
    above = CellDescription(fixtures=[box])
    assert environment_checker(wall_cloud(), cell=above, margin_m=0.01, **args).free(q[None])[0]
    assert not environment_checker(wall_cloud(), cell=above, margin_m=0.06, **args).free(q[None])[0]
    low = BoxShape(center=tuple(mid + np.array([0.0, 0.0, 0.1])), size=(0.3, 0.3, 0.2))
    res = environment_checker(
        wall_cloud(), cell=CellDescription(fixtures=[low]), margin_m=0.01, **args
    ).check(q[None])
    assert res.collides[0] and not res.self_collision[0]


def post_cloud() -> PixelCloud:
    """A camera at (1.5, 0, 0.15) looking back at the robot along −x: a small post at
    x = 0.3 m (|y| ≤ 0.04 m, 0.05 ≤ z ≤ 0.25 m) hides the shoulder; the rest of the view
    is a far wall at x = −2 m."""
    T = camera((1.5, 0.0, 0.15), np.array([0.0, 1.0, 0.0]), np.array([-1.0, 0.0, 0.0]))
    d = rays(T)
    p = T[:3, 3] + 1.2 * d  # on x = 0.3
    post = (np.abs(p[..., 1]) <= 0.04) & (p[..., 2] >= 0.05) & (p[..., 2] <= 0.25)
    return backproject(np.where(post, 1.2, 3.5), K, T)


def test_robot_zone_exempts_base_and_shoulder_from_the_shadow() -> None:
    q = HOME
    cloud = post_cloud()
    c, r, frame = arm_spheres(q)
    hit = policy(CellDescription(), cloud=cloud).hits(c, r)
    assert hit[frame == 1].any() and not hit[frame >= 2].any()  # only the shoulder is hidden
    args: dict[str, Any] = {"known_free_path": None, "tool": TOOL, "robot": UR10E, "margin_m": 0.01}
    assert environment_checker(cloud, cell=CellDescription(), **args).free(q[None])[0]
    res = environment_checker(cloud, cell=CellDescription(robot_zone_free=False), **args).check(
        q[None]
    )
    assert res.collides[0]
    assert build_sphere_model(TOOL, UR10E).primitives[int(res.body[0])].frame == 1


# -- floor -----------------------------------------------------------------------------------


def floor_cloud(seed: int = 0) -> PixelCloud:
    """Floor z = −0.4 m seen from (0.8, 0, 1.0) straight down (x ±0.75 m, y ±0.56 m) with
    2 mm depth noise, a box top at z = 0.1 m over a quarter of it and a 10 cm pit at
    z = −0.6 m."""
    T = camera((0.8, 0.0, 1.0), np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, -1.0]))
    d = rays(T)
    xy = T[:2, 3] + 1.4 * d[..., :2]  # where the rays meet the floor
    D = np.full((H, W), 1.4)
    D[(xy[..., 0] > 0.8) & (xy[..., 1] > 0.0)] = 0.9
    D[(np.abs(xy[..., 0] - 0.5) < 0.05) & (np.abs(xy[..., 1] + 0.3) < 0.05)] = 1.6
    D += np.random.default_rng(seed).normal(0.0, 0.002, D.shape)
    return backproject(D, K, T)


def test_seen_floor_finds_a_synthetic_floor() -> None:
    z = seen_floor(floor_cloud(), 0.02)
    print(f"seen floor: {z:+.4f} m (true −0.4000 m)")
    assert z is not None and -0.400 < z < -0.392  # top of the noise band: measured −0.3930
    assert seen_floor(wall_cloud(), 0.02) is None  # nothing horizontal below the mount
    # a vertical wall below the mounting plane is no floor either
    T = camera((0.5, 0.0, -0.5), np.array([0.0, -1.0, 0.0]), np.array([1.0, 0.0, 0.0]))
    assert seen_floor(backproject(np.ones((H, W)), K, T), 0.02) is None
    # the policy takes it when the cell states none; a stated floor wins
    assert policy(CellDescription(), cloud=floor_cloud()).floor_z_m == pytest.approx(z)
    assert policy(CellDescription(floor_z_m=-0.5), cloud=floor_cloud()).floor_z_m == -0.5
    below = np.array([-1.0, 1.5, -0.45])  # out of view, under the floor
    assert policy(CellDescription(), cloud=floor_cloud()).hits(below, 0.02)
    assert not policy(CellDescription(), cloud=floor_cloud()).hits(
        below + np.array([0, 0, 0.1]), 0.02
    )


# -- the cell file ---------------------------------------------------------------------------


def full_cell() -> CellDescription:
    return CellDescription(
        mount_z_m=0.02,
        floor_z_m=-0.6,
        unseen="occupied",
        below_mount="seen_only",
        continuation_m=0.2,
        continuation_shell_m=0.05,
        robot_zone_free=False,
        robot_zone_radius_m=0.3,
        free_zones=[
            BoxShape(center=(0.1, 0.2, 0.3), size=(0.4, 0.5, 0.6), rpy=(0.1, 0.2, 0.3)),
            CylinderShape(center=(0.0, 0.0, 1.0), radius=0.3, height=0.5),
        ],
        fixtures=[
            Platform(bottom_z=-0.6, size_xy=(0.5, 0.5)),
            TableTop(top_z=-0.1, center_xy=(1.2, 0.0), size_xy=(1.0, 2.0), yaw=0.1),
            CylinderShape(center=(1.0, -1.0, 0.5), radius=0.1, height=2.0, rpy=(0.0, 0.3, 0.0)),
        ],
    )


def test_load_cell_round_trips_yaml_and_json(tmp_path: Path) -> None:
    cell = full_cell()
    doc = cell.model_dump(mode="json")
    (tmp_path / "cell.yaml").write_text(yaml.safe_dump(doc))
    (tmp_path / "cell.json").write_text(json.dumps(doc))
    assert load_cell(tmp_path / "cell.yaml") == cell
    assert load_cell(tmp_path / "cell.json") == cell
    (tmp_path / "empty.yaml").write_text("{}\n")
    assert load_cell(tmp_path / "empty.yaml") == CellDescription()
    # geometry of the shapes: a platform is a box from bottom to top, a table top a slab
    T, h = cell.boxes("fixtures")
    assert np.allclose(h[0], [0.25, 0.25, 0.3]) and np.allclose(T[0, :3, 3], [0, 0, -0.3])
    assert np.allclose(h[1], [0.5, 1.0, 0.025]) and np.isclose(T[1, 2, 3], -0.125)
    Tc, rh = cell.cylinders("fixtures")
    assert np.allclose(rh, [[0.1, 1.0]]) and np.allclose(
        Tc[0, :3, 2], [np.sin(0.3), 0, np.cos(0.3)]
    )


@pytest.mark.parametrize(
    ("text", "loc", "words"),
    [
        (
            "fixtures: [{type: box, center: [0, 0, 0], size: [0.1, -0.2, 0.1]}]",
            "fixtures.0.box.size.1",
            "greater than 0",
        ),
        ("continuation_m: -0.1", "continuation_m", "greater than or equal to 0"),
        ("mount_z_m: high", "mount_z_m", "valid number"),
        ("mount_z: 0.1", "mount_z", "Extra inputs"),
        ("unseen: maybe", "unseen", "'free' or 'occupied'"),
        ("free_zones: [{type: sphere, center: [0, 0, 0]}]", "free_zones.0", "sphere"),
        (
            "fixtures: [{type: cylinder, center: [0, 0], radius: 0.1, height: 1}]",
            "fixtures.0.cylinder.center.2",
            "Field required",
        ),
        (
            "fixtures: [{type: platform, top_z: 0, bottom_z: 0.2, size_xy: [1, 1]}]",
            "fixtures.0.platform",
            "top_z (0.0 m) must be above bottom_z (0.2 m)",
        ),
        ("floor_z_m: .nan", "floor_z_m", "finite"),
        ("- 1\n- 2", "the document", "valid dictionary"),
    ],
)
def test_load_cell_names_the_bad_field(tmp_path: Path, text: str, loc: str, words: str) -> None:
    p = tmp_path / "cell.yaml"
    p.write_text(text)
    with pytest.raises(PlanInputError) as err:
        load_cell(p)
    msg = err.value.message
    assert f"cell.yaml': {loc}: " in msg and words in msg, msg
    assert err.value.field == ("cell" if loc == "the document" else f"cell.{loc}")


def test_load_cell_unreadable(tmp_path: Path) -> None:
    with pytest.raises(PlanInputError, match="cannot read cell file"):
        load_cell(tmp_path / "missing.yaml")
    (tmp_path / "bad.json").write_text("{mount_z_m: 0}")
    with pytest.raises(PlanInputError, match="cannot read cell file"):
        load_cell(tmp_path / "bad.json")


def test_example_cell_loads_and_is_the_one_in_the_docs() -> None:
    cell = load_cell(ROOT / "examples" / "cell.yaml")
    assert cell.free_zones and {type(f) for f in cell.fixtures} == {
        BoxShape,
        CylinderShape,
        TableTop,
        Platform,
    }
    # every field of the schema is set explicitly in the example
    example = yaml.safe_load((ROOT / "examples" / "cell.yaml").read_text())
    assert set(example) == set(CellDescription.model_fields)
    docs = (ROOT / "docs" / "collision.md").read_text()
    blocks = re.findall(r"```yaml\n(.*?)```", docs, flags=re.S)
    assert any(yaml.safe_load(b) == example for b in blocks), (
        "docs/collision.md's example differs from examples/cell.yaml"
    )
    # a robot at its home configuration in this cell is free
    checker = environment_checker(
        wall_cloud(), known_free_path=HOME[None], cell=cell, tool=TOOL, robot=UR10E, margin_m=0.01
    )
    assert checker.free(HOME[None])[0]


# -- end to end ------------------------------------------------------------------------------


def test_a_fixture_in_the_robots_way_is_avoided(hull_case: HullCase) -> None:
    """A box between the robot and the right part of the region: without it the planner
    reaches through that space, with it every kept configuration (waypoints, transfers,
    approach) keeps the margin to the box, and the waypoints behind it are rejected."""
    import fcl

    from backend.planning import FclRobot, make_plan

    scene, cloud, cap = hull_case.scene, hull_case.cloud, hull_case.capture
    roi = Roi((roi_on_surface(scene, cloud, (-0.1, 0.5), (0.2, 0.5)),))
    centre, size = np.array([0.95, 0.35, 0.35]), np.array([0.08, 0.3, 0.5])
    cell = CellDescription(fixtures=[BoxShape(center=tuple(centre), size=tuple(size))])
    base = make_plan(cap, roi, spacing_m=0.04)
    fixed = make_plan(cap, roi, spacing_m=0.04, cell=cell)

    robot = FclRobot(TOOL)
    box = fcl.CollisionObject(fcl.Box(*size), fcl.Transform(np.eye(3), centre))

    def closest(path: F64) -> float:
        out = np.inf
        for q in path:
            robot.set_configuration(q)
            out = min(out, robot.min_distance([box]))
        return float(out)

    behind = base.raster.points[:, 1] > centre[1] - 0.5 * size[1]
    kept0 = np.zeros(len(base.raster), dtype=bool)
    kept0[base.waypoint_index] = True
    kept1 = np.zeros(len(fixed.raster), dtype=bool)
    kept1[fixed.waypoint_index] = True
    print(
        f"behind the box: {int((kept0 & behind).sum())} waypoints kept without it, "
        f"{int((kept1 & behind).sum())} with it; rejected {fixed.meta['rejection_breakdown']}"
    )
    assert np.array_equal(base.raster.points, fixed.raster.points)
    assert (kept0 & behind).sum() > 100  # measured 143
    assert closest(base.joint_path[behind[base.waypoint_index]]) <= 0.0  # reached through it
    assert (kept1 & behind).sum() == 0  # measured 0
    reasons = {r.reason for r in fixed.cspace.rejected if behind[r.index]}
    assert reasons and reasons <= {"collision", "no_transfer"}
    assert (kept1 & ~behind).sum() > 100  # the rest of the region is still planned
    paths = [fixed.joint_path, *(t.path for t in fixed.transfers)]
    if fixed.approach is not None:
        paths.append(fixed.approach.path)
    assert min(closest(p) for p in paths) > 0.01 - 1e-3
