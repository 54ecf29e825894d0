"""Indication regions against exact shapes drawn on a grid."""

from __future__ import annotations

import numpy as np
import pytest

from backend.ndt import CScanGrid, find_regions, threshold_mask


def _grid(img: np.ndarray, cell: float = 0.002) -> CScanGrid:
    return CScanGrid(img, np.array([0.1, -0.2]), cell, np.ones(img.shape, dtype=np.int64))


def test_rectangles_and_discs_at_random_places_are_measured() -> None:
    rng = np.random.default_rng(5)
    cell = 0.002
    for _ in range(10):
        img = np.full((150, 200), 12e-3)
        img[rng.random(img.shape) < 0.002] = 2e-3  # single stray cells: below min area
        cx, cy = rng.uniform(0.08, 0.32), rng.uniform(0.08, 0.22)
        a, b = rng.uniform(0.04, 0.12), rng.uniform(0.03, 0.06)
        x = 0.1 + (np.arange(200) + 0.5) * cell
        y = -0.2 + (np.arange(150) + 0.5) * cell
        X, Y = np.meshgrid(x, y)
        disc = rng.random() < 0.5
        inside = (
            ((X - cx - 0.1) / (a / 2)) ** 2 + ((Y - cy + 0.2) / (a / 2)) ** 2 <= 1
            if disc
            else (np.abs(X - cx - 0.1) <= a / 2) & (np.abs(Y - cy + 0.2) <= b / 2)
        )
        img[inside] = 4e-3
        img[:3] = np.nan
        g = _grid(img)
        regs = find_regions(g, threshold_mask(g, below=0.9 * 12e-3), min_area_m2=1e-4)
        assert len(regs) == 1
        r = regs[0]
        true_area = np.pi * a * a / 4 if disc else a * b
        np.testing.assert_allclose(r.center_2d, [cx + 0.1, cy - 0.2], atol=0.5 * cell)
        assert r.area_m2 == pytest.approx(true_area, rel=0.06)
        want = (a, a) if disc else (max(a, b), min(a, b))
        np.testing.assert_allclose(r.size_m, want, atol=1.5 * cell)


def test_above_threshold_and_nan_cells() -> None:
    img = np.full((20, 20), np.nan)
    img[2:8, 2:8] = 100.0
    img[10:19, 10:19] = 10.0
    g = _grid(img)
    assert threshold_mask(g, above=40.0).sum() == 36
    assert [r.area_m2 for r in find_regions(g, threshold_mask(g, above=5.0), min_area_m2=0)] == [
        pytest.approx(81 * 4e-6),
        pytest.approx(36 * 4e-6),
    ]
