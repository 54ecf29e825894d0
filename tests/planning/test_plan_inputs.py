"""Bad planning input gets a clear error naming the problem (hull_section, station 0)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

sim_capture = pytest.importorskip("sim.capture")

from backend.core.errors import InvalidInputError  # noqa: E402
from backend.perception.capture import Capture, load_capture  # noqa: E402
from backend.perception.roi import Roi, rectangle  # noqa: E402
from backend.planning.errors import NoPlanError, PlanInputError  # noqa: E402
from backend.planning.plan import make_plan  # noqa: E402


@pytest.fixture(scope="module")
def capture(tmp_path_factory: pytest.TempPathFactory) -> Capture:
    d: Path = tmp_path_factory.mktemp("cap")
    sim_capture.write_capture(sim_capture.capture_station("hull_section", 0), d)
    return load_capture(d)


def test_region_outside_the_image(capture: Capture) -> None:
    with pytest.raises(InvalidInputError, match="selects no pixel of the"):
        make_plan(capture, Roi((rectangle(1400, 800, 1500, 900),)))


def test_region_where_the_camera_saw_no_part(capture: Capture) -> None:
    # a 24 × 24 px window without depth (a port hole, past the hull's end): off the part
    void = (capture.depth_m <= 0).astype(np.int64)
    integral = np.pad(void.cumsum(0).cumsum(1), ((1, 0), (1, 0)))
    w = 24
    full = (integral[w:, w:] - integral[:-w, w:] - integral[w:, :-w] + integral[:-w, :-w]) == w * w
    v, u = np.argwhere(full)[0]
    with pytest.raises(PlanInputError, match=r"no depth data|does not overlap the located part"):
        make_plan(capture, Roi((rectangle(u + 1, v + 1, u + w - 1, v + w - 1),)))


def test_region_no_configuration_reaches(capture: Capture) -> None:
    # a 0.6 m safety margin: every configuration of every waypoint is too close
    with pytest.raises(NoPlanError, match="no waypoint has a collision-free configuration"):
        make_plan(capture, Roi((rectangle(500, 300, 600, 360),)), margin_m=0.6)


def test_invalid_options_name_the_option(capture: Capture) -> None:
    roi = Roi((rectangle(500, 300, 600, 360),))
    with pytest.raises(PlanInputError, match="standoff_m must be > 0"):
        make_plan(capture, roi, standoff_m=0.0)
    with pytest.raises(PlanInputError, match="strategy must be one of closest, longest, shortest"):
        make_plan(capture, roi, strategy="fastest")  # type: ignore[arg-type]
    with pytest.raises(PlanInputError, match="spacing_m must be > 0"):
        make_plan(capture, roi, spacing_m=-0.01)
