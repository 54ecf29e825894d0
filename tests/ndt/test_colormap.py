"""The shared NDT colour map against OpenCV's viridis."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from backend.ndt import NAN_RGB, colormap, viridis_table


def test_ends_clipping_and_no_data() -> None:
    c = colormap(np.array([0.0, 1.0, np.nan, 5.0, -1.0, np.inf, -np.inf]), 0.0, 1.0)
    assert c.dtype == np.uint8 and c.shape == (7, 3)
    np.testing.assert_array_equal(c[0], [68, 1, 84])  # viridis' dark violet
    np.testing.assert_array_equal(c[1], [253, 231, 37])  # and its yellow
    np.testing.assert_array_equal(c[2], NAN_RGB)
    np.testing.assert_array_equal(c[3], c[1])  # clipped above
    np.testing.assert_array_equal(c[4], c[0])  # and below
    np.testing.assert_array_equal(c[5:], [NAN_RGB, NAN_RGB])
    grey = colormap(np.array([np.nan]), 0.0, 1.0, nan_rgb=(90, 90, 90))
    np.testing.assert_array_equal(grey, [[90, 90, 90]])


def test_is_opencv_viridis_on_seeded_random_fields() -> None:
    rng = np.random.default_rng(11)
    for _ in range(20):
        shape = tuple(int(n) for n in rng.integers(1, 40, size=int(rng.integers(1, 4))))
        v = rng.normal(size=shape) * rng.uniform(1e-6, 1e3) + rng.uniform(-1e3, 1e3)
        lo, hi = sorted(rng.choice(v.ravel(), size=2))
        levels = (np.clip((v - lo) / (hi - lo if hi > lo else 1.0), 0, 1) * 255).astype(np.uint8)
        expected = cv2.applyColorMap(levels.reshape(-1, 1), cv2.COLORMAP_VIRIDIS)[:, 0, ::-1]
        got = colormap(v, float(lo), float(hi))
        assert got.shape == (*shape, 3)
        np.testing.assert_array_equal(got.reshape(-1, 3), expected)


def test_table_is_read_only_and_monotone_in_lightness() -> None:
    t = viridis_table()
    assert t.shape == (256, 3) and not t.flags.writeable
    with pytest.raises(ValueError):
        t[0] = 0
    lightness = t.astype(float) @ [0.299, 0.587, 0.114]
    assert np.all(np.diff(lightness) > -1.0)  # viridis only brightens (up to rounding)


def test_degenerate_range_uses_a_unit_span() -> None:
    np.testing.assert_array_equal(colormap([2.0, 2.5, 3.0], 2.0, 2.0), colormap([0, 0.5, 1], 0, 1))
