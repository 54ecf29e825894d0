"""Bad planning input gets a clear error naming the problem (hull_section, station 0)."""

from __future__ import annotations

from pathlib import Path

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


def test_region_inside_a_port_hole_is_not_on_the_part(capture: Capture) -> None:
    # the port hole of station 0's view: the camera measures nothing of the part there
    with pytest.raises(PlanInputError, match=r"no depth data|does not overlap the located part"):
        make_plan(capture, Roi((rectangle(200, 250, 270, 310),)))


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
