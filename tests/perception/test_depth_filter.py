"""Filling the part's depth dropouts (glare, specular loss) and nothing else."""

from __future__ import annotations

import numpy as np
import pytest

from backend.perception import fill_surface_gaps

H, W = 360, 640
K = np.array([[502.3, 0.0, 319.5], [0.0, 502.3, 179.5], [0.0, 0.0, 1.0]])


def _plane(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Exact depth (H, W) of a random plane 0.5-0.9 m away tilted up to 35°, and its
    pixel grid (u, v)."""
    n = np.array([*rng.uniform(-0.5, 0.5, 2), -1.0])
    n /= np.linalg.norm(n)
    d0 = rng.uniform(0.5, 0.9)
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
    # plane n·x = n·(0, 0, d0); a point on the ray at depth z is z·ray
    depth = (n[2] * d0) / (rays @ n)
    return depth, np.stack([u, v], -1)


def _paint(rng: np.random.Generator, shape: tuple[int, ...], base: float) -> np.ndarray:
    rgb = np.full((*shape, 3), base) + rng.normal(0.0, 3.0, (*shape, 3))
    return np.clip(rgb, 0, 255).astype(np.uint8)


@pytest.mark.parametrize("seed", range(5))
def test_a_glare_spot_running_out_of_the_region_is_filled_inside_it(seed: int) -> None:
    """A glare disc joined, outside the region, to the background beyond the part's
    edge: cut at the region's border it is the part's surface (colour and ring agree)
    and takes the plane's depth; the background stays empty."""
    rng = np.random.default_rng(seed)
    truth, uv = _plane(rng)
    u, v = uv[..., 0], uv[..., 1]
    depth = truth.astype(np.float32).copy()
    rgb = _paint(rng, (H, W), rng.uniform(30, 90))
    background = v < 60 + 0.1 * u  # beyond the part's top edge: no depth, a grey floor
    depth[background] = 0.0
    rgb[background] = _paint(rng, (int(background.sum()),), 160)
    cu, cv, r = rng.uniform(300, 500), rng.uniform(150, 250), rng.uniform(40, 70)
    disc = (u - cu) ** 2 + (v - cv) ** 2 < r * r
    strip = (np.abs(u - cu) < 6) & (v < cv)  # joins the disc to the background
    depth[disc | strip] = 0.0
    mask = np.zeros((H, W), dtype=bool)
    mask[int(cv - 0.5 * r) :, : int(cu + 0.5 * r)] = True  # cuts the disc and the strip
    out = fill_surface_gaps(depth, rgb, mask)
    want = disc & mask
    assert out.filled[want].all()
    assert not out.filled[~mask].any()
    assert not out.filled[background].any()
    err = np.abs(out.depth_m[want] - truth[want])
    assert err.max() < 1e-4  # exact plane: float32 and the fit only
    assert np.array_equal(out.depth_m[~mask], depth[~mask])


@pytest.mark.parametrize("seed", range(3))
def test_a_hole_onto_a_brighter_floor_and_a_stepped_ring_stay_empty(seed: int) -> None:
    rng = np.random.default_rng(seed)
    truth, uv = _plane(rng)
    u, v = uv[..., 0], uv[..., 1]
    depth = truth.astype(np.float32).copy()
    rgb = _paint(rng, (H, W), 60)
    hole = (u - 200) ** 2 + (v - 180) ** 2 < 45**2  # the floor seen through it, lit
    depth[hole] = 0.0
    rgb[hole] = _paint(rng, (int(hole.sum()),), 130)
    gap = (np.abs(u - 470) < 30) & (np.abs(v - 180) < 30)  # on a 4 cm step of the part
    depth[(u > 470) & ~gap] += 0.04
    depth[gap] = 0.0
    out = fill_surface_gaps(depth, rgb, np.ones((H, W), dtype=bool))
    assert not out.filled.any()
    assert out.n_gaps == 0 and out.n_refused == 2
