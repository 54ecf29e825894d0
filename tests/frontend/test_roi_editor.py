"""The region editor: clicks to polygons, holes by the even-odd rule, undo and clear."""

from __future__ import annotations

import numpy as np
import pytest

from frontend.viewer._roi import RoiEditor
from frontend.viewer.errors import RoiEditError


def _square(ed: RoiEditor, u0: float, v0: float, u1: float, v1: float) -> None:
    for u, v in ((u0, v0), (u1, v0), (u1, v1), (u0, v1)):
        ed.add_vertex(u, v)
    ed.close()


def test_polygon_inside_another_is_a_hole() -> None:
    ed = RoiEditor(200, 100)
    _square(ed, 10, 10, 109, 89)  # pixel centres 10..109 x 10..89 → 100 x 80
    assert int(ed.mask().sum()) == 100 * 80
    _square(ed, 40, 30, 59, 49)  # 20 x 20 hole
    m = ed.mask()
    assert int(m.sum()) == 100 * 80 - 20 * 20
    assert not m[40, 50] and m[15, 15]
    doc = ed.to_json()
    assert len(doc["polygons"]) == 2 and doc["polygons"][1][0] == [40.0, 30.0]
    assert ed.roi().polygons[0].shape == (4, 2)


def test_close_needs_three_vertices_and_area() -> None:
    ed = RoiEditor(64, 64)
    ed.add_vertex(1, 1)
    ed.add_vertex(10, 1)
    with pytest.raises(RoiEditError, match="at least 3 vertices; 2 clicked"):
        ed.close()
    ed.add_vertex(20, 1)  # collinear: zero area
    with pytest.raises(RoiEditError, match="must cover >= 1 px"):
        ed.close()
    with pytest.raises(RoiEditError, match="no region"):
        ed.roi()


def test_undo_removes_vertex_then_polygon_and_clear() -> None:
    ed = RoiEditor(64, 64)
    _square(ed, 0, 0, 10, 10)
    ed.add_vertex(20, 20)
    ed.undo()
    assert ed.current == [] and len(ed.polygons) == 1
    ed.undo()
    assert ed.is_empty
    ed.add_rectangle(0, 0, 63, 63)
    assert int(ed.mask().sum()) == 64 * 64
    assert "1 polygon, 4096 px selected" in ed.summary()
    ed.clear()
    assert ed.is_empty and not ed.mask().any()


def test_vertices_are_clamped_and_cancelling_polygons_select_nothing() -> None:
    ed = RoiEditor(50, 40)
    ed.add_vertex(-5, 100)
    assert ed.current == [(0.0, 39.0)]
    ed.clear()
    _square(ed, 5, 5, 20, 20)
    _square(ed, 5, 5, 20, 20)
    assert not ed.mask().any()
    np.testing.assert_array_equal(ed.polygons[0], ed.polygons[1])
