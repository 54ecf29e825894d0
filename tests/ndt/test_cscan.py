"""C-scan binning, and a defect footprint recovered from a gated C-scan of the simulated probe."""

from __future__ import annotations

import numpy as np
import pytest

from backend.hardware import UltrasonicProbe
from backend.ndt import NdtError, cscan_grid, front_wall, gate
from sim.ndt import SimUltrasonicProbe, UtProbeConfig
from sim.structure import DefectKind, LocalStructure
from tests.ndt.structures import RectDefect, flat_cfrp


def test_binning_means_and_leaves_unmeasured_cells_nan() -> None:
    pts = np.array([[0.0, 0.0], [0.004, 0.001], [0.012, 0.0], [0.012, 0.021]])
    grid = cscan_grid(pts, [1.0, 3.0, 5.0, 7.0], 0.01)
    assert grid.image.shape == (3, 2)
    assert grid.image[0, 0] == 2.0 and grid.image[0, 1] == 5.0 and grid.image[2, 1] == 7.0
    assert np.isnan(grid.image[1]).all() and np.isnan(grid.image[2, 0])
    assert grid.count[0, 0] == 2
    mx = cscan_grid(pts, [1.0, 3.0, 5.0, 7.0], 0.01, reduce="max")
    assert mx.image[0, 0] == 3.0
    x, _y = grid.cell_centers()
    np.testing.assert_allclose(x, [0.005, 0.015])
    rows, cols = grid.cell_of(pts)
    assert rows.tolist() == [0, 0, 0, 2] and cols.tolist() == [0, 0, 1, 1]


def test_bad_grid_inputs() -> None:
    with pytest.raises(NdtError, match="cell_m must be > 0"):
        cscan_grid(np.zeros((1, 2)), [1.0], 0.0)
    with pytest.raises(NdtError, match=r"points_2d must be \(N, 2\)"):
        cscan_grid(np.zeros((2, 3)), [1.0, 2.0], 0.01)


@pytest.mark.parametrize("frequency_hz", [5e6, 10e6])
def test_gated_cscan_recovers_the_defect_footprint(frequency_hz: float) -> None:
    defect = RectDefect(0.012, 0.042, 0.010, 0.030, 0.003, DefectKind.delamination)
    rng = np.random.default_rng(7)

    def query(points_base: np.ndarray) -> tuple[LocalStructure, np.ndarray]:
        # The couplant film is smooth over the 6 mm beam (a per-ray random film would
        # scramble the phases the beam sums coherently).
        x, y = points_base[:, 0], points_base[:, 1]
        film = 0.3e-3 + 0.2e-3 * np.sin(x / 0.011) * np.cos(y / 0.013)
        return flat_cfrp(points_base[:, :2], [defect]), film

    probe = SimUltrasonicProbe(
        lambda: np.eye(4),
        query,
        rng=rng,
        config=UtProbeConfig(frequency_hz=frequency_hz, duration_s=25e-6, beam_radius_m=3e-3),
    )
    assert isinstance(probe, UltrasonicProbe)
    cell = 0.002
    xs = np.arange(cell / 2, 0.056, cell)
    X, Y = np.meshgrid(xs, np.arange(cell / 2, 0.040, cell))
    xy = np.stack([X.ravel(), Y.ravel()], axis=1)
    # Leave one raster row unscanned: the C-scan must show it as NaN.
    xy = xy[np.abs(xy[:, 1] - 0.035) > 1e-6]
    T = np.tile(np.eye(4), (xy.shape[0], 1, 1))
    T[:, :2, 3] = xy
    scans = probe.fire_at(T)

    fs = probe.config.sample_rate_hz
    fw = front_wall(scans, sample_rate_hz=fs, search_end_s=20e-6)
    # Defect gate: between the front wall and the back wall (7 mm ≈ 4.75 µs).
    g = gate(scans, 0.8e-6, 4.2e-6, sample_rate_hz=fs, trigger_s=fw.time_of_flight_s)
    grid = cscan_grid(xy, g.amplitude, cell, origin_m=[0.0, 0.0])
    assert np.isnan(grid.image[17]).all() and np.isfinite(grid.image[16]).all()

    # −6 dB sizing: the footprint is where the gate reads above half its maximum.
    found = grid.image >= 0.5 * np.nanmax(grid.image)
    xc, yc = grid.cell_centers()
    truth = defect.contains(np.stack(np.meshgrid(xc, yc), axis=-1))
    measured = np.isfinite(grid.image)
    inter = np.sum(found & truth & measured)
    union = np.sum((found | truth) & measured)
    assert inter / union >= 0.5
    # A sizing that ignores the data (the whole plate) would score far lower.
    assert np.sum(truth & measured) / np.sum(measured) < 0.35
