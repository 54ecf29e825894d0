"""The document models: their schemas in docs/ are current, and they refuse what is wrong."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from backend.formats import (
    SCHEMAS,
    CameraDocument,
    RoiDocument,
    WaypointPlanDocument,
    first_error,
)
from backend.formats.schemas import schema_text

DOCS = Path(__file__).resolve().parents[2] / "docs" / "schemas"


@pytest.mark.parametrize("name", sorted(SCHEMAS))
def test_schema_in_docs_is_generated_from_its_model(name: str) -> None:
    path = DOCS / name
    assert path.is_file(), f"docs/schemas/{name} is missing: run python -m backend.formats"
    assert path.read_text(encoding="utf-8") == schema_text(SCHEMAS[name]), (
        f"docs/schemas/{name} is stale: run python -m backend.formats"
    )


def test_every_schema_in_docs_has_a_model() -> None:
    assert {p.name for p in DOCS.glob("*.json")} == set(SCHEMAS)


def _error(model: type, data: object) -> tuple[str, str]:
    with pytest.raises(ValidationError) as info:
        model.model_validate(data)  # type: ignore[attr-defined]
    return first_error(info.value)


def test_waypoint_plan_reads_rows_and_columns_alike() -> None:
    rng = np.random.default_rng(3)
    p, n = rng.normal(size=(7, 3)), rng.normal(size=(7, 3))
    seg = rng.integers(0, 3, 7)
    rows = WaypointPlanDocument.model_validate(
        {
            "waypoints": [
                {"p": a.tolist(), "n": b.tolist(), "segment": int(s)}
                for a, b, s in zip(p, n, seg, strict=True)
            ],
            "source": "kept as metadata",
        }
    )
    cols = WaypointPlanDocument.model_validate(
        {"waypoints": {"p": p.tolist(), "n": n.tolist(), "segment": seg.tolist()}}
    )
    assert rows.waypoints == cols.waypoints
    assert rows.model_extra == {"source": "kept as metadata"}
    assert rows.approach_path == []


def test_waypoint_plan_names_what_is_wrong() -> None:
    wp = [{"p": [0.5, 0.0, 0.1], "n": [0.0, 0.0, 1.0]}]
    assert _error(WaypointPlanDocument, {"tool_poses": []})[0] == "waypoints"
    assert "non-zero" in _error(WaypointPlanDocument, {"waypoints": [{**wp[0], "n": [0, 0, 0]}]})[1]
    msg = _error(WaypointPlanDocument, {"waypoints": wp, "tool_poses": [np.eye(4).tolist()] * 2})[1]
    assert "tool_poses has 2 entries for 1 waypoints" in msg
    loc = _error(WaypointPlanDocument, {"waypoints": [{"p": [0, 0], "n": [0, 0, 1]}]})[0]
    assert loc.startswith("waypoints.0.p")
    assert (
        "as many normals"
        in _error(WaypointPlanDocument, {"waypoints": {"p": [[0, 0, 0]], "n": []}})[1]
    )


def test_roi_names_the_polygon_and_vertex() -> None:
    ok = [[0, 0], [10, 0], [10, 10]]
    assert RoiDocument.model_validate({"polygons": [ok]}).polygons == [ok]
    assert "polygon 1 has 2 vertices" in _error(RoiDocument, {"polygons": [ok, ok[:2]]})[1]
    assert (
        "vertex 2 is not finite"
        in _error(RoiDocument, {"polygons": [[[0, 0], [10, 0], [float("nan"), 10]]]})[1]
    )
    assert "encloses 0.00 px²" in _error(RoiDocument, {"polygons": [[[0, 0], [1, 0], [2, 0]]]})[1]
    assert _error(RoiDocument, {"polygons": [ok], "extra": 1})[0] == "extra"


def test_camera_document_checks_intrinsics_poses_and_the_path() -> None:
    K = [[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]]
    base = {"width": 640, "height": 480, "K": K, "depth_scale": 0.001}
    T = np.eye(4).tolist()
    cam = CameraDocument.model_validate({**base, "T_base_camera": T, "scene": "s"})
    assert cam.model_extra == {} and cam.scene == "s"
    bad_R = np.diag([1.0, 1.0, -1.0, 1.0]).tolist()
    assert _error(CameraDocument, {**base, "T_base_camera": bad_R}) == (
        "T_base_camera",
        "rotation part is not a proper rotation matrix",
    )
    q = [0.0, -1.0, 1.0, -1.0, -1.5, 0.0]
    far = [0.0, -1.0, 3.5, -1.0, -1.5, 0.0]  # elbow beyond +pi
    loc, msg = _error(
        CameraDocument,
        {**base, "T_base_camera": T, "joint_positions": q, "joint_path_to_capture": [far, q]},
    )
    assert loc == "joint_path_to_capture" and "row 0: elbow_joint = 3.5 rad" in msg
