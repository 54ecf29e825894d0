"""Filled C-scans over the probe face against brute-force geometry."""

from __future__ import annotations

import numpy as np
import pytest

from backend.ndt import NdtError, footprint_grid


def _brute(p, v, ax, cell, face, origin, shape, resolve):  # type: ignore[no-untyped-def]
    h, w = shape
    out = np.full((h, w), np.nan)
    cnt = np.zeros((h, w), dtype=int)
    for i in range(h):
        for j in range(w):
            c = origin + (np.array([j, i]) + 0.5) * cell
            best, key = np.nan, np.inf
            for k in range(len(p)):
                d = c - p[k]
                a = ax[k] / np.linalg.norm(ax[k])
                u, t = d @ a, d @ [-a[1], a[0]]
                if abs(u) <= face / 2 and abs(t) <= face / 2:
                    cnt[i, j] += 1
                    kk = d @ d if resolve == "nearest" else -v[k]
                    if kk < key:
                        best, key = v[k], kk
            out[i, j] = best
    return out, cnt


@pytest.mark.parametrize("resolve", ["nearest", "max"])
def test_fill_is_the_brute_force_fill_on_seeded_random_shots(resolve: str) -> None:
    rng = np.random.default_rng(3)
    for _ in range(4):
        n = int(rng.integers(1, 12))
        p = rng.uniform(0.0, 0.06, (n, 2))
        v = rng.normal(size=n)
        ax = rng.normal(size=(n, 2))
        origin, shape, cell, face = np.array([-0.01, -0.005]), (38, 41), 0.002, 0.025
        g = footprint_grid(
            p, v, cell, face_m=face, origin_m=origin, shape=shape, x_axes_2d=ax, resolve=resolve
        )  # type: ignore[arg-type]
        want, cnt = _brute(p, v, ax, cell, face, origin, shape, resolve)
        np.testing.assert_array_equal(g.count, cnt)
        np.testing.assert_array_equal(np.isnan(g.image), np.isnan(want))
        np.testing.assert_allclose(g.image[~np.isnan(want)], want[~np.isnan(want)])


def test_one_shot_covers_its_face_and_nan_wins_its_cells() -> None:
    g = footprint_grid(
        [[0.05, 0.05]], [1.0], 0.001, face_m=0.025, origin_m=[0, 0], shape=(100, 100)
    )
    assert (g.count > 0).sum() * 1e-6 == pytest.approx(0.025**2, rel=0.09)
    assert np.nanmax(g.image) == 1.0
    # A NaN reading (no echo) is a scanned cell without a value, not a hole to fill.
    g2 = footprint_grid(
        [[0.04, 0.05], [0.06, 0.05]],
        [1.0, np.nan],
        0.002,
        face_m=0.025,
        origin_m=[0, 0],
        shape=(50, 50),
    )
    assert np.isnan(g2.image[25, 32]) and g2.count[25, 32] > 0 and g2.image[25, 18] == 1.0


def test_bad_inputs() -> None:
    with pytest.raises(NdtError, match="resolve must be"):
        footprint_grid(
            [[0, 0]], [1], 0.002, face_m=0.02, origin_m=[0, 0], shape=(2, 2), resolve="mean"
        )  # type: ignore[arg-type]
    with pytest.raises(NdtError, match="face_m must be > 0"):
        footprint_grid([[0, 0]], [1], 0.002, face_m=0.0, origin_m=[0, 0], shape=(2, 2))
