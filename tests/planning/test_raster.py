"""Raster path against the true surface of the synthetic hull (SPEC §5.3)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from backend.planning.errors import PlanInputError
from backend.planning.raster import raster_path
from tests.perception.synthetic import distance_to_part, sigma_z
from tests.planning.conftest import HOLE, ROI_HOLE_RADIUS, HullCase

APERTURE = 0.025


@pytest.fixture(scope="module")
def raster(hull_case: HullCase):  # type: ignore[no-untyped-def]
    region = hull_case.roi.mask(1280, 720)
    return raster_path(hull_case.cloud, region, spacing_m=0.020, step_m=0.010)


def test_waypoints_lie_on_true_surface_within_camera_noise(hull_case: HullCase, raster) -> None:  # type: ignore[no-untyped-def]
    d = distance_to_part(hull_case.scene, raster.points)
    depth = (raster.points - hull_case.cloud.camera_center) @ hull_case.cloud.T_base_camera[:3, 2]
    three_sigma = 3 * sigma_z(depth)
    print(
        f"waypoint-to-surface distance [mm]: median {1e3 * np.median(d):.3f} "
        f"p95 {1e3 * np.percentile(d, 95):.3f} max {1e3 * d.max():.3f}; "
        f"3σ at the depth range {1e3 * three_sigma.min():.2f}-{1e3 * three_sigma.max():.2f}"
    )
    assert np.all(d <= three_sigma)


def test_normals_point_out_of_the_true_surface(hull_case: HullCase, raster) -> None:  # type: ignore[no-untyped-def]
    s = hull_case.scene
    y, z = raster.points[:, 1], raster.points[:, 2]
    # outward normal of x = x0 − bulge(y, z): gradient of (x0 − bulge − x) points to −x side
    eps = 1e-5
    dy = (s.surface(y + eps, z) - s.surface(y - eps, z)) / (2 * eps)
    dz = (s.surface(y, z + eps) - s.surface(y, z - eps)) / (2 * eps)
    n = np.cross(dz, dy)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    n *= np.sign(n[:, :1]) * -1  # toward the robot (−x)
    ang = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", n, raster.normals), -1, 1)))
    print(f"normal error [deg]: median {np.median(ang):.3f} max {ang.max():.3f}")
    assert np.max(ang) < 3.0


def worst_gap(raster) -> float:  # type: ignore[no-untyped-def]
    """Largest distance [m] from a waypoint of one line to the next line (true surface:
    waypoints are within a fraction of a mm of it), away from segment ends and the hole."""
    worst = 0.0
    lines = np.unique(raster.line)
    seg = raster.segment
    seg_end = np.r_[True, seg[1:] != seg[:-1]] | np.r_[seg[1:] != seg[:-1], True]
    near_hole = np.hypot(raster.points[:, 1] - HOLE[0], raster.points[:, 2] - HOLE[1]) < (
        ROI_HOLE_RADIUS + APERTURE
    )
    for a, b in itertools.pairwise(lines):
        ia, ib = np.nonzero(raster.line == a)[0], np.nonzero(raster.line == b)[0]
        A, B = raster.points[ia], raster.points[ib]
        d = np.linalg.norm(A[:, None] - B[None], axis=2)
        j = np.argmin(d, axis=1)
        # A points beyond the ends of B's segments overhang (slanted region edge, the
        # hole's rim) and are not a gap between lines; around the hole there is no surface
        inner = ~seg_end[ib[j]] & ~near_hole[ia]
        if inner.any():
            worst = max(worst, float(d[np.arange(len(A)), j][inner].max()))
    return worst


def test_adjacent_lines_never_farther_apart_than_aperture(raster) -> None:  # type: ignore[no-untyped-def]
    worst = worst_gap(raster)
    print(f"largest gap between adjacent lines: {1e3 * worst:.2f} mm")
    assert worst <= APERTURE
    assert worst > 0.010  # lines were reduced, not kept at pixel spacing


def test_no_waypoint_in_the_port_hole(hull_case: HullCase, raster) -> None:  # type: ignore[no-untyped-def]
    from backend.perception.roi import polygon_mask

    hole = polygon_mask(hull_case.hole_polygon_px, 1280, 720)
    uv = np.rint(raster.pixels).astype(int)
    inside_poly = hole[uv[:, 1], uv[:, 0]]
    assert not inside_poly.any()
    r = np.hypot(raster.points[:, 1] - HOLE[0], raster.points[:, 2] - HOLE[1])
    assert r.min() > HOLE[2]
    # the lines through the hole are split into two segments each
    assert np.unique(raster.segment).size > np.unique(raster.line).size


def test_snake_order_and_tool_frames(raster) -> None:  # type: ignore[no-untyped-def]
    T = raster.T_base_tcp
    R = T[:, :3, :3]
    assert np.allclose(np.einsum("nji,njk->nik", R, R), np.eye(3), atol=1e-9)
    assert np.allclose(np.linalg.det(R), 1.0)
    assert np.allclose(T[:, :3, 2], -raster.normals, atol=1e-9)
    steps = np.diff(raster.points, axis=0)
    same = raster.segment[1:] == raster.segment[:-1]
    # x is the line's direction in the tangent plane (its canonical sense: it does not
    # turn on the snake's turns), averaged over a few waypoints: along the chord of
    # +-3 waypoints of its segment, and turning little between two
    from backend.planning.raster import TRAVEL_HALF_WINDOW

    h = TRAVEL_HALF_WINDOW

    i = np.arange(len(raster.points))
    seg = raster.segment
    starts = np.r_[0, np.nonzero(seg[1:] != seg[:-1])[0] + 1]
    which = np.repeat(np.arange(starts.size), np.diff(np.r_[starts, i.size]))
    ends = np.r_[starts[1:], i.size] - 1
    chord = (
        raster.points[np.minimum(i + h, ends[which])]
        - raster.points[np.maximum(i - h, starts[which])]
    )
    long = np.linalg.norm(chord, axis=1) > 0.02
    cos = np.abs(np.einsum("ij,ij->i", chord[long], T[long, :3, 0])) / np.linalg.norm(
        chord[long], axis=1
    )
    print(f"tool x vs the chord: min cos {cos.min():.4f}")
    assert np.all(cos > 0.99)
    turn = np.einsum("ij,ij->i", T[:-1][same, :3, 0], T[1:][same, :3, 0])
    print(f"tool x between neighbours: min cos {turn.min():.5f}")
    assert np.all(turn > 0.995)
    step_len = np.linalg.norm(steps[same], axis=1)
    assert step_len.max() <= 0.0105
    # successive lines run in opposite directions (boustrophedon) while tool x keeps
    # the lines' canonical sense (no wrist turn at the snake's turns)
    run = [np.diff(raster.points[raster.line == k][[0, -1]], axis=0)[0] for k in range(3)]
    assert run[0] @ run[1] < 0 and run[1] @ run[2] < 0
    first = [raster.T_base_tcp[raster.line == k][0, :3, 0] for k in range(3)]
    assert first[0] @ first[1] > 0 and first[1] @ first[2] > 0


def test_padding_fills_a_band_of_dropped_depth(hull_case: HullCase) -> None:
    cloud = hull_case.cloud
    region = hull_case.roi.mask(1280, 720)
    # drop 60 pixel rows of depth (a specular band): ~35 mm on the surface at this range
    rows = np.arange(300, 360)
    keep = ~np.isin(cloud.pixels[:, 1], rows)
    sub = cloud.subset(keep)
    r = raster_path(sub, region, spacing_m=0.020, step_m=0.010)
    assert r.interpolated.any()
    assert worst_gap(r) <= APERTURE
    d = distance_to_part(hull_case.scene, r.points[r.interpolated])
    assert d.max() < 0.003  # interpolated lines are snapped onto the local plane fit


def test_bad_options_are_rejected(hull_case: HullCase) -> None:
    region = hull_case.roi.mask(1280, 720)
    with pytest.raises(PlanInputError, match="spacing_m must be > 0"):
        raster_path(hull_case.cloud, region, spacing_m=0.0)
    with pytest.raises(PlanInputError, match="direction must be 'rows' or 'cols'"):
        raster_path(hull_case.cloud, region, direction="diagonal")  # type: ignore[arg-type]
    with pytest.raises(PlanInputError, match="no valid depth"):
        raster_path(hull_case.cloud, np.zeros((720, 1280), bool))


def test_columns_direction(hull_case: HullCase) -> None:
    r = raster_path(hull_case.cloud, hull_case.roi.mask(1280, 720), direction="cols")
    d = distance_to_part(hull_case.scene, r.points)
    assert d.max() < 0.003
    # column lines run vertically on the hull (z changes along a segment)
    seg0 = r.points[r.segment == 0]
    assert np.ptp(seg0[:, 2]) > 5 * np.ptp(seg0[:, 1])


@pytest.mark.parametrize("perturb_m", [0.0, 0.002])
def test_line_selection_decides_like_line_gap(hull_case: HullCase, perturb_m: float) -> None:
    """The batched decision of line selection equals ``line_gap(a, b) <= spacing`` on
    seeded pairs, also for points moved off their pixels' rays (the bound then comes
    from the points, not from the cloud)."""
    import dataclasses

    from backend.planning.line_set import line_gap
    from backend.planning.raster_lines import _lines_from_region

    rng = np.random.default_rng(3)
    cloud = hull_case.cloud
    if perturb_m:
        noise = rng.normal(0.0, perturb_m, cloud.points.shape)
        cloud = dataclasses.replace(cloud, points=cloud.points + noise, ray_error_m=np.inf)
    region = hull_case.roi.mask(1280, 720)
    for direction in ("rows", "cols"):
        lines = _lines_from_region(cloud, region, direction, 0.02)
        n = len(lines.lines)
        decided = 0
        for _ in range(12):
            i = int(rng.integers(0, n - 2))
            js = np.unique(np.clip(i + rng.integers(1, 60, 10), 0, n - 1))
            s = float(rng.uniform(0.005, 0.04))
            got = lines.within_many(i, js, s)
            want = [line_gap(lines.lines[i], lines.lines[j]) <= s for j in js]
            assert got.tolist() == want
            decided += len(js)
        assert decided > 100


def test_windowed_nearest_neighbour_is_exact(hull_case: HullCase) -> None:
    """The ray-window search finds each point's nearest neighbour on another line, as
    a k-d tree does, and the same overhang flag as the full rule, rows and columns."""
    from backend.planning.raster_lines import _lines_from_region

    rng = np.random.default_rng(5)
    region = hull_case.roi.mask(1280, 720)
    for direction in ("rows", "cols"):
        ls = _lines_from_region(hull_case.cloud, region, direction, 0.02)
        n = len(ls.lines)
        i = rng.integers(0, n, 400)
        j = np.clip(i + rng.integers(-40, 41, 400), 0, n - 1)
        g = ls._start[i] + (rng.random(400) * np.diff(ls._start)[i]).astype(np.intp)
        up2 = ls._dist2(ls._at(j, ls._col[g]), ls._X[g], ls._Y[g], ls._Z[g])
        d, over = ls._nearest(j, g, up2)
        for k in range(400):
            B = ls.lines[j[k]]
            dt, kk = B.tree.query([ls._X[g[k]], ls._Y[g[k]], ls._Z[g[k]]])
            end, lo, hi = B.run_bounds()
            al = ls._along[g[k]]
            assert abs(d[k] - dt) <= 1e-12
            assert over[k] == (end[kk] and (al < lo[kk] - 0.5 or al > hi[kk] + 0.5))
        win = ls._window(j, g, up2)
        assert np.mean(win[:, 1] - win[:, 0] + 1) < 0.05 * np.mean(np.diff(ls._start))
        assert over.any()  # some points overhang the other line
