"""UT on the built-in ``cfrp_plate`` scene: a line of A-scans across each delamination.

The part's own ``structure_at`` drives the A-scan model and the backend's gates read the
result back; the back wall must sit at the plate's 7 mm and each defect echo at the depth the
scene file gives it, exactly where the scene puts the defect.
"""

from __future__ import annotations

import numpy as np
import pytest

from backend.ndt import gate
from sim.scene import load_scene
from sim.world import build_world
from tests.ndt.structures import first_echo_depth, line_scans

FS = 100e6
WEDGE_DELAY_M = 0.010


@pytest.fixture(scope="module")
def plate():  # type: ignore[no-untyped-def]
    return build_world(load_scene("cfrp_plate")).part


@pytest.mark.parametrize("frequency_hz", [5e6, 10e6])
@pytest.mark.parametrize("defect_index", [0, 1])
def test_line_of_ascans_shows_back_wall_and_defect(
    plate, defect_index: int, frequency_hz: float
) -> None:  # type: ignore[no-untyped-def]
    defect = plate.defects[defect_index]
    cx, cy = defect.patch.T_part_patch[:2, 3]
    x = np.arange(cx - 0.08, cx + 0.08, 0.002)
    points = np.stack([x, np.full_like(x, cy), np.zeros_like(x)], axis=1)
    structure = plate.structure_at(points)
    _film, scans = line_scans(
        structure, WEDGE_DELAY_M, frequency_hz, np.random.default_rng(7 + defect_index)
    )
    fw, depth = first_echo_depth(scans, plate.material.velocity_m_s)

    # Half-width of the footprint along the line (part x), from the patch's axes.
    along = np.abs(defect.patch.T_part_patch[0, :2]) @ defect.patch.half_extents_m
    inside = np.abs(x - cx) < along - 0.004
    near_strut = np.min(np.abs(x[:, None] - plate.strut_x[None, :]), axis=1)
    on_strut = near_strut < 0.5 * plate.p.strut_width - 0.004
    clear = (np.abs(x - cx) > along + 0.004) & (near_strut > 0.5 * plate.p.strut_width + 0.004)
    outside = clear
    assert inside.sum() >= 10 and outside.sum() >= 10
    # Within 4 mm of a rim the beam straddles the edge, and over a bonded strut the back
    # wall loses energy into the strut: there the echo may fall below the threshold.
    # Everywhere else an echo is always found.
    assert np.all(np.isfinite(depth[inside | outside]))
    # Back wall at the plate thickness away from the defect ...
    assert np.max(np.abs(depth[outside] - 0.007)) < 0.1e-3
    # ... and the delamination echo at its true depth over its true footprint.
    assert np.max(np.abs(depth[inside] - defect.depth_m)) < 0.15e-3
    # Struts show as a weaker back wall where no delamination hides them.
    back = gate(scans, 4.2e-6, 5.3e-6, sample_rate_hz=FS, trigger_s=fw.time_of_flight_s)
    strut_only = on_strut & (structure.defect_kind == 0)
    if strut_only.any():
        assert np.max(back.amplitude[strut_only]) < 0.5 * np.median(back.amplitude[clear])
    found = np.nan_to_num(depth, nan=0.007) < 0.007 - 0.5e-3
    truth = structure.defect_kind != 0
    assert np.mean(found == truth) >= 0.95
