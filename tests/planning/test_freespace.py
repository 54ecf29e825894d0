"""FreeSpace (backend.planning.freespace) against a brute-force reference built from the
depth image itself: shadow behind every pixel, the continuation band past the edges,
the no-data fill, the shell, and ``in_view``.

The reference samples points of each ball and looks up the depth of the pixel each
point falls in (inside the image: the observed depth, no-data pixels the farthest of
their nearest valid pixels; past exactly one edge, within the band: along the plane of
the last seen strip or at the border pixel's depth, whichever is nearer). A sampled
point behind that depth proves the ball reaches occupied space, so FreeSpace must
report it; the converse share (free balls reported) is measured and bounded.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import distance_transform_edt

from backend.core.transforms import rpy_to_matrix
from backend.planning.freespace import FreeSpace

F64 = NDArray[np.float64]
W, H = 160, 120
K = np.array([[150.0, 0.0, 80.0], [0.0, 150.0, 60.0], [0.0, 0.0, 1.0]])
CONTINUATION_M = 0.3
STRIP_PX = 16  # the strip inside each edge whose plane is continued [px]
HOLE = (120, 80, 8)  # no-data disc (u, v, radius) [px]


def tilted_depth() -> np.ndarray:
    """A plane tilted about the camera's y axis (z = 1 + 0.5 x) with a bump and a
    no-data hole, seen by a camera at the origin looking along +z; depth [m] (H, W).

    Inverse depth is affine in u on the plane: it grows toward the left edge (the
    surface approaches the camera there) and falls toward the right edge (receding).
    The bump and the hole stay clear of the 16 px strips inside the edges.
    """
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    xn = (u - K[0, 2]) / K[0, 0]
    D = 1.0 / (1.0 - 0.5 * xn)  # ray (xn, yn, 1)·t on z = 1 + 0.5 x
    D[(u - 50) ** 2 + (v - 40) ** 2 < 100] -= 0.2  # bump toward the camera
    D[(u - HOLE[0]) ** 2 + (v - HOLE[1]) ** 2 < HOLE[2] ** 2] = 0.0  # no data
    return D.astype(np.float32)


def camera_pose() -> F64:
    """A camera pose (4, 4) that is not the identity (rotation and offset)."""
    T = np.eye(4)
    T[:3, :3] = rpy_to_matrix((0.3, -0.2, 0.5))
    T[:3, 3] = [0.4, -0.3, 0.9]
    return T


def free_space(D: np.ndarray, T: F64, **kwargs: float) -> FreeSpace:
    """FreeSpace of a depth image with the strip this module's reference assumes."""
    return FreeSpace.from_depth(D, K, T, strip_px=STRIP_PX, **kwargs)  # type: ignore[arg-type]


def filled_reference(D: np.ndarray) -> np.ndarray:
    """Depth [m] per pixel with no-data pixels at the *farthest* depth among the valid
    pixels within 1.5 px of their nearest-valid distance (whatever pixel the fill picks
    among near ties, its depth is not beyond this one)."""
    valid = D > 0
    dist = distance_transform_edt(~valid)
    out = D.astype(np.float64).copy()
    vv, uu = np.nonzero(valid)
    for v, u in zip(*np.nonzero(~valid), strict=True):
        d = np.hypot(uu - u, vv - v)
        out[v, u] = D[vv, uu][d <= dist[v, u] + 1.5].max()
    return out


def continuation_reference(Df: np.ndarray, L: float) -> dict[str, tuple[F64, F64, F64]]:
    """Per side: the border pixels' inverse depth w_b [1/m], outward gradient of the
    inverse depth from the border pixel and the pixel ``STRIP_PX`` inside it (clamped
    ≥ 0) [1/(m px)], and the band width ``f·L·w_b`` [px] (a pixel narrower)."""
    w = 1.0 / Df
    k = STRIP_PX
    out = {}
    for name, border, inner, f in (
        ("left", w[:, 0], w[:, k], K[0, 0]),
        ("right", w[:, -1], w[:, -1 - k], K[0, 0]),
        ("top", w[0], w[k], K[1, 1]),
        ("bottom", w[-1], w[-1 - k], K[1, 1]),
    ):
        g = np.maximum((border - inner) / k, 0.0)
        out[name] = (border, g, np.floor(f * L * border) - 1.0)
    return out


def reference_depth(
    Df: np.ndarray, sides: dict[str, tuple[F64, F64, F64]], u: np.ndarray, v: np.ndarray
) -> F64:
    """Depth [m] of the surface at pixels (u, v) (integers, any range): the image inside,
    the continuation past exactly one edge within its band, inf elsewhere (no claim)."""
    out = np.full(u.shape, np.inf)
    inu, inv = (u >= 0) & (u < W), (v >= 0) & (v < H)
    m = inu & inv
    out[m] = Df[v[m], u[m]]
    for name, sel, delta, along in (
        ("left", (u < 0) & inv, -u, v),
        ("right", (u >= W) & inv, u - (W - 1), v),
        ("top", (v < 0) & inu, -v, u),
        ("bottom", (v >= H) & inu, v - (H - 1), u),
    ):
        wb, g, band = sides[name]
        a = np.clip(along, 0, len(wb) - 1)
        ok = sel & (delta <= band[a])
        out[ok] = 1.0 / (wb[a[ok]] + g[a[ok]] * delta[ok])
    return out


def sample_balls(rng: np.random.Generator, c: F64, r: F64, T: F64, m: int = 400) -> F64:
    """(n, m + 1, 3) points of balls (camera frame): surface and inside, plus the point of
    each ball farthest from the optical centre along its centre's ray."""
    n = len(c)
    s = rng.normal(size=(n, m, 3))
    s /= np.linalg.norm(s, axis=2, keepdims=True)
    s[:, m // 4 :] *= rng.random((n, m - m // 4, 1)) ** (1 / 3)
    pc = (c - T[:3, 3]) @ T[:3, :3]
    far = pc + r[:, None] * pc / np.linalg.norm(pc, axis=1, keepdims=True)
    return np.concatenate([pc[:, None] + r[:, None, None] * s, far[:, None]], axis=1)


def reference_occupied(
    Df: np.ndarray, sides: dict[str, tuple[F64, F64, F64]], pts: F64, tol_m: float = 1e-4
) -> NDArray[np.bool_]:
    """(n,) True where a sampled point (n, m, 3) (camera frame) lies behind the reference
    depth of its pixel by more than ``tol_m`` [m] (float32 rounding of the image)."""
    p = pts.reshape(-1, 3)
    z = p[:, 2]
    f = np.nonzero(z > 1e-6)[0]
    u = np.rint(K[0, 0] * p[f, 0] / z[f] + K[0, 2]).clip(-1e6, 1e6).astype(np.int64)
    v = np.rint(K[1, 1] * p[f, 1] / z[f] + K[1, 2]).clip(-1e6, 1e6).astype(np.int64)
    occ = np.zeros(len(p), dtype=bool)
    occ[f] = z[f] >= reference_depth(Df, sides, u, v) + tol_m
    return np.asarray(occ.reshape(pts.shape[:2]).any(axis=1))


def random_balls(rng: np.random.Generator, n: int, T: F64) -> tuple[F64, F64]:
    """Ball centres (n, 3) in the base frame [m] spread over the view, its continuation
    band and beyond, and radii (n,) [m]."""
    xn = rng.uniform(-1.1, 1.1, n)
    yn = rng.uniform(-0.85, 0.85, n)
    z = rng.uniform(0.05, 1.8, n)
    pc = np.column_stack([xn * z, yn * z, z])
    return pc @ T[:3, :3].T + T[:3, 3], rng.uniform(0.005, 0.15, n)


def test_balls_reaching_occupied_space_are_never_passed() -> None:
    D = tilted_depth()
    T = camera_pose()
    fs = free_space(D, T, continuation_m=CONTINUATION_M)
    Df = filled_reference(D)
    sides = continuation_reference(Df, CONTINUATION_M)
    rng = np.random.default_rng(0)
    c, r = random_balls(rng, 6000, T)
    hit = fs.shadow_hits(c, r)
    pts = sample_balls(rng, c, r, T)
    occ = reference_occupied(Df, sides, pts)
    # the reference finds balls behind the image, behind the continuation and free ones
    pc = (c - T[:3, 3]) @ T[:3, :3]
    u = K[0, 0] * pc[:, 0] / pc[:, 2] + K[0, 2]
    v = K[1, 1] * pc[:, 1] / pc[:, 2] + K[1, 2]
    past_edge = (u < -r * K[0, 0] / pc[:, 2]) | (u > W + r * K[0, 0] / pc[:, 2]) | (v < 0) | (v > H)
    assert occ.sum() > 1500 and (~occ).sum() > 1500 and (occ & past_edge).sum() > 200
    missed = np.nonzero(occ & ~hit)[0]
    assert missed.size == 0, f"balls reaching occupied space passed as free: {c[missed[:5]]}"
    image, band = fs.shadow_parts(c, r)
    assert np.array_equal(image | band, hit)
    fp = float((hit & ~occ).sum() / (~occ).sum())
    print(f"shadow: {occ.sum()} of {len(c)} balls occupied, false positives {fp:.1%} of free")
    assert fp < 0.22  # measured 19.5 %


def test_reference_catches_a_surface_placed_too_far() -> None:
    """The check above can fail: FreeSpace of the same image 5 cm deeper (or without a
    continuation) passes balls the reference proves occupied."""
    D = tilted_depth()
    T = camera_pose()
    Df = filled_reference(D)
    sides = continuation_reference(Df, CONTINUATION_M)
    rng = np.random.default_rng(1)
    c, r = random_balls(rng, 3000, T)
    occ = reference_occupied(Df, sides, sample_balls(rng, c, r, T))
    deeper = free_space(np.where(D > 0, D + 0.05, 0.0), T)
    missed = int((occ & ~deeper.shadow_hits(c, r)).sum())
    print(f"surface 5 cm deeper: {missed} of {occ.sum()} occupied balls passed")
    assert missed > 20  # measured 36
    short = free_space(D, T, continuation_m=0.0)
    missed = int((occ & ~short.shadow_hits(c, r)).sum())
    print(f"no continuation: {missed} occupied balls passed")
    assert missed > 200  # measured 430


def test_balls_well_in_front_of_the_surface_are_free() -> None:
    """Balls whose far side is ≥ 10 % nearer than every depth within 10 px of their
    projection (inside the image) are reported free, nearly all of them."""
    D = tilted_depth()
    fs = free_space(D, np.eye(4))
    Df = filled_reference(D)
    rng = np.random.default_rng(2)
    n = 4000
    u = rng.uniform(12, W - 13, n)
    v = rng.uniform(12, H - 13, n)
    z = rng.uniform(0.3, 1.2, n)
    r = rng.uniform(0.005, 0.05, n)
    c = np.column_stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z])
    ui, vi = np.rint(u).astype(int), np.rint(v).astype(int)
    off = np.arange(-10, 11)
    dmin = np.array([Df[np.ix_(b + off, a + off)].min() for a, b in zip(ui, vi, strict=True)])
    half_px = K[0, 0] * r / (z - r)  # the ball's projected radius, about
    sel = (z + r <= 0.9 * dmin) & (half_px < 8) & (z - r > 0.05)
    assert sel.sum() > 800
    fp = float(fs.shadow_hits(c[sel], r[sel]).mean())
    print(f"well in front: {sel.sum()} balls, {fp:.2%} reported in the shadow")
    assert fp < 0.01  # measured 0


def test_in_front_free_behind_occupied_edge_extended_and_no_data_filled() -> None:
    D = tilted_depth()
    fs = free_space(D, np.eye(4), continuation_m=CONTINUATION_M)
    r = 0.02
    # on the optical axis the plane is at z = 1
    assert not fs.shadow_hits(np.array([0.0, 0.0, 0.9]), r)
    assert fs.shadow_hits(np.array([0.0, 0.0, 1.0]), r)  # touching the surface
    assert fs.shadow_hits(np.array([0.0, 0.0, 1.3]), r)  # behind it
    # past the right edge the surface recedes: continued at the border's depth
    zb = float(D[60, W - 1])
    xb = (W - 1 + 10 - K[0, 2]) / K[0, 0]  # 10 px past the edge
    assert fs.shadow_hits(np.array([xb * (zb + 0.05), 0.0, zb + 0.05]), 0.01)
    assert not fs.shadow_hits(np.array([xb * (zb - 0.05), 0.0, zb - 0.05]), 0.01)
    # past the left edge it approaches: continued along its plane z = 1 + 0.5 x,
    # nearer than the border's depth
    xl = (-20 - K[0, 2]) / K[0, 0]  # 20 px past the edge
    zp = 1.0 / (1.0 - 0.5 * xl)  # on the plane
    z0 = float(D[60, 0])
    assert zp < z0 - 0.03
    assert fs.shadow_hits(np.array([xl * (zp + 0.02), 0.0, zp + 0.02]), 0.005)
    assert not fs.shadow_hits(np.array([xl * (zp - 0.02), 0.0, zp - 0.02]), 0.005)
    # beyond the band (0.3 m at the border's depth: 45 px) nothing is continued
    xo = (-120 - K[0, 2]) / K[0, 0]
    assert not fs.shadow_hits(np.array([xo * 1.5, 0.0, 1.5]), 0.01)
    # behind the camera plane: never in the shadow
    assert not fs.shadow_hits(np.array([0.0, 0.0, -0.5]), r)
    # the no-data hole is plugged at its rim's depth, not free behind it
    x = np.array([(HOLE[0] - K[0, 2]) / K[0, 0], (HOLE[1] - K[1, 2]) / K[1, 1], 1.0])
    uu, vv = np.meshgrid(np.arange(W), np.arange(H))
    d = np.hypot(uu - HOLE[0], vv - HOLE[1])
    rim = D[(d >= HOLE[2]) & (d < HOLE[2] + 2)]
    assert rim.min() > 0
    assert fs.shadow_hits(x * (float(rim.max()) + 0.02), 0.005)
    assert not fs.shadow_hits(x * (float(rim.min()) - 0.02), 0.005)


def plane_w(u: np.ndarray) -> np.ndarray:
    """Inverse depth [1/m] of the tilted plane of :func:`tilted_depth` at pixel column u."""
    return np.asarray(1.0 - 0.5 * (u - K[0, 2]) / K[0, 0])


def test_an_approaching_plane_is_continued_along_itself() -> None:
    """Past the left edge the plane approaches the camera: ``w_b + g·Δ`` at Δ px past the
    border pixel is not behind the plane (noise-free, so no smoothing may move it)."""
    fs = free_space(tilted_depth(), np.eye(4))
    left = fs.sides[0]
    delta = np.arange(0, 57)  # the band: f·L·w_b ≈ 57 px
    w = left.w[0][:, None] + left.g[0][:, None] * delta
    behind = 1.0 - w / plane_w(-delta.astype(np.float64))
    print(f"continuation along the plane: w up to {behind.max():.2e} (relative) behind it")
    assert behind.max() < 1e-5  # float32 depth


def test_the_border_depth_holds_up_to_the_corners() -> None:
    """Past the top edge (the plane does not change along v, g = 0) no column's
    continuation lies behind its own border pixel's depth, the corners included."""
    D = tilted_depth()
    top = free_space(D, np.eye(4)).sides[2]
    assert np.allclose(top.g[0], 0.0, atol=1e-9)
    behind = 1.0 - top.w[0] * D[0].astype(np.float64)
    print(f"border depth along the top edge: w up to {behind.max():.2e} (relative) behind it")
    assert behind.max() < 1e-5


def test_shell_limits_the_continuation_shadow() -> None:
    """With a shell, a ball deeper than it behind the continued surface is not in its
    shadow; one just behind the surface still is; the image's own shadow is unlimited."""
    D = tilted_depth()
    zb = float(D[60, W - 1])
    xb = (W - 1 + 10 - K[0, 2]) / K[0, 0]
    fs = free_space(D, np.eye(4), shell_m=0.1)
    near, deep = zb + 0.05, zb + 0.4
    assert fs.shadow_hits(np.array([xb * near, 0.0, near]), 0.01)
    assert not fs.shadow_hits(np.array([xb * deep, 0.0, deep]), 0.01)
    image, band = free_space(D, np.eye(4)).shadow_parts(
        np.array([[xb * deep, 0.0, deep]]), np.array([0.01])
    )
    assert band[0] and not image[0]
    assert fs.shadow_hits(np.array([0.0, 0.0, 2.5]), 0.01)  # deep behind the image


def test_in_view() -> None:
    """``in_view`` is True only where the whole ball projects into the image, farther than
    ``near_m``; balls well inside the image are in view."""
    D = tilted_depth()
    T = camera_pose()
    fs = free_space(D, T)
    rng = np.random.default_rng(3)
    c, r = random_balls(rng, 6000, T)
    r = r / 3
    view = fs.in_view(c, r)
    pts = sample_balls(rng, c, r, T, m=200)
    z = pts[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * pts[..., 0] / z + K[0, 2]
        v = K[1, 1] * pts[..., 1] / z + K[1, 2]
    inside = (z > fs.near_m) & (u >= -0.5) & (u <= W - 0.5) & (v >= -0.5) & (v <= H - 0.5)
    assert inside.all(axis=1)[view].all(), "a ball partly out of the image is in view"
    # balls whose exact silhouette (per image axis, x/z over the ball ranges over
    # tan(φ ± β), φ the centre's angle in that axis's plane, sin β = ρ / distance) lies
    # 1 px inside the image (the footprint's rounding pixel): in view
    pc = (c - T[:3, 3]) @ T[:3, :3]
    bounds = []
    for a, f, ctr in ((pc[:, 0], K[0, 0], K[0, 2]), (pc[:, 1], K[1, 1], K[1, 2])):
        phi = np.arctan2(a, pc[:, 2])
        beta = np.arcsin(np.minimum(r / np.hypot(a, pc[:, 2]), 1.0))
        ok = np.abs(phi) + beta < 1.5  # in front, away from 90°
        lo = np.where(ok, f * np.tan(phi - beta) + ctr, -np.inf)
        hi = np.where(ok, f * np.tan(phi + beta) + ctr, np.inf)
        bounds.append((lo, hi))
    (u0, u1), (v0, v1) = bounds
    deep = (pc[:, 2] - r > 0.05) & (u0 >= 1.0) & (u1 <= W - 2.0) & (v0 >= 1.0) & (v1 <= H - 2.0)
    assert deep.sum() > 1000 and view[deep].all()
    # and a ball whose silhouette reaches past the edge is not
    out = (pc[:, 2] - r > 0.05) & ((u0 < -0.5) | (u1 > W - 0.5) | (v0 < -0.5) | (v1 > H - 0.5))
    assert out.sum() > 1000 and not view[out].any()
    share = view.sum() / inside.all(axis=1).sum()
    print(f"in view: {view.sum()} balls, {share:.1%} of those whose samples all project inside")
    assert share > 0.92  # measured 94.9 %
    assert not fs.in_view(T[:3, 3] - 0.5 * T[:3, 2], 0.01)  # behind the camera
    assert not fs.in_view(T[:3, 3] + 0.01 * T[:3, 2], 0.005)  # nearer than near_m


def test_balls_at_the_camera_plane_are_shadow_only_in_the_view() -> None:
    """A ball reaching the camera plane has no footprint: it counts as shadow where it
    meets the view's frustum (widened by the continuation) and reaches the nearest
    depth, not beside the camera."""
    fs = free_space(tilted_depth(), np.eye(4))
    x = np.array([[0.0, 0.0, 0.01], [3.0, 0.0, 0.01], [0.0, -3.0, 0.01], [0.0, 0.0, 0.01]])
    r = np.array([0.8, 0.8, 0.8, 0.05])
    hit = fs.shadow_hits(x, r)
    assert hit.tolist() == [True, False, False, False]


def test_an_occluding_edge_is_no_slope() -> None:
    """A near plate across the bottom strip in front of a far floor (a step in depth
    between the border strip and the strip inside it): the step adds no gradient, so the
    plate is continued at its own depth past the edge, not toward the camera; a plane
    that does approach the camera across the same strip still is."""
    _, v = np.meshgrid(np.arange(W), np.arange(H))
    D = np.full((H, W), 1.4, dtype=np.float32)  # the floor
    D[v >= H - STRIP_PX // 2] = 0.5  # the plate, up to half the strip in from the edge
    fs = free_space(D, np.eye(4))
    bottom = fs.sides[3]
    assert np.allclose(bottom.g[0], 0.0), bottom.g[0].max()
    assert np.allclose(bottom.w[0], 2.0, rtol=1e-6)  # the plate's own 1/0.5 m
    # a ball just in front of the plate's depth, 20 px past the bottom edge: free
    y = (H - 1 + 20 - K[1, 2]) / K[1, 1]
    assert not fs.shadow_hits(np.array([0.0, y * 0.45, 0.45]), 0.01)
    # a plane that approaches the camera toward the bottom edge keeps its gradient
    yn = (v - K[1, 2]) / K[1, 1]
    slope = (1.0 / (1.0 + 0.5 * yn)).astype(np.float32)  # z = 1 − 0.5 y
    g = free_space(slope, np.eye(4)).sides[3].g[0]
    assert g.min() > 0.5 * 0.5 / K[1, 1]
