"""roi.json validation and the even-odd rule (SPEC §5.2)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from backend.perception.errors import RoiError
from backend.perception.roi import Roi, load_roi, parse_roi, rectangle, roi_mask


def test_inner_polygon_cuts_a_hole() -> None:
    roi = Roi((rectangle(10, 10, 89, 49), rectangle(40, 20, 59, 39)))
    m = roi_mask(roi, 100, 60)
    assert m[15, 15] and not m[30, 50] and not m[5, 5]
    assert m.sum() == 80 * 40 - 20 * 20
    # a third polygon inside the hole selects again (odd coverage)
    m3 = roi_mask(Roi((*roi.polygons, rectangle(45, 25, 54, 34))), 100, 60)
    assert m3[30, 50] and m3.sum() == m.sum() + 100


@pytest.mark.parametrize(
    ("doc", "message"),
    [
        ({"polygons": []}, "roi.polygons: List should have at least 1 item"),
        ({"polygons": [[[0, 0], [1, 1]]]}, "polygon 0 has 2 vertices"),
        ({"polygons": [[[0, 0], [5, 0], [5, 5, 1]]]}, "polygon 0 vertex 2 must be [u, v]"),
        ({"polygons": [[[0, 0], [5, 0], [10, 0]]]}, "encloses 0.00 px"),
        ({"regions": []}, "roi.polygons: Field required"),
    ],
)
def test_invalid_documents_name_the_problem(doc: dict, message: str) -> None:  # type: ignore[type-arg]
    with pytest.raises(RoiError) as err:
        parse_roi(doc)
    assert message in err.value.message


def test_roundtrip_and_outside_image(tmp_path) -> None:  # type: ignore[no-untyped-def]
    roi = Roi((rectangle(0, 0, 9, 9),))
    p = tmp_path / "roi.json"
    p.write_text(json.dumps(roi.to_json()))
    assert np.array_equal(load_roi(p).polygons[0], roi.polygons[0])
    with pytest.raises(RoiError, match="selects no pixel"):
        roi_mask(Roi((rectangle(500, 500, 600, 600),)), 100, 60)
    with pytest.raises(RoiError, match="is not valid JSON"):
        parse_roi("{")
