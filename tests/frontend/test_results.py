"""Plan documents, TCP traces and twins as the page draws them."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
import trimesh

from backend.robot import fk, load_tool_calibration
from frontend.viewer._results import (
    UNSCANNED_RGB,
    plan_from_document,
    tcp_positions,
    twin_from_npz,
)


def test_plan_document_to_view() -> None:
    doc = {
        "waypoints": [
            {"p": [0.5, 0.0, 0.1], "n": [0, 0, 1], "segment": 0},
            {"p": [0.52, 0.0, 0.1], "n": [0, 0, 1], "segment": 0},
        ],
        "rejected": [{"index": 7, "p": [0.6, 0.1, 0.1], "reason": "collision"}],
        "joint_path": [[0.1, -1.2, 1.3, -1.6, -1.5, 0.2], [0.0] * 6],
        "strategy": "longest",
        "approach": {"duration_s": 2.5, "used_rrt": False},
    }
    v = plan_from_document("p1", doc)
    assert v.points.shape == (2, 3) and v.normals.shape == (2, 3)
    np.testing.assert_allclose(v.rejected, [[0.6, 0.1, 0.1]])
    np.testing.assert_allclose(v.q_start, doc["joint_path"][0])
    assert "longest" in v.summary and "joint line" in v.summary
    empty = plan_from_document("p2", {"waypoints": [], "rejected": [], "joint_path": []})
    assert empty.points.shape == (0, 3) and empty.q_start is None


def test_tcp_positions_match_fk_and_tool() -> None:
    q = np.array([[0.3, -1.1, 1.4, -1.9, -1.57, 0.4], [1.0, -2.0, 2.0, -1.0, 1.0, 0.0]])
    tool = load_tool_calibration("cw_probe")
    p = tcp_positions(q)
    for i in range(2):
        T = fk(q[i])[0] @ tool.T_flange_tcp
        np.testing.assert_allclose(p[i], T[:3, 3], atol=1e-12)
    # The tcp sits 0.23 m along the flange z axis.
    flange = fk(q)
    assert np.linalg.norm(p - flange[:, :3, 3], axis=1) == pytest.approx([0.23, 0.23], abs=1e-9)


def _twin_files() -> tuple[bytes, bytes]:
    mesh = trimesh.creation.box(extents=[0.4, 0.4, 0.02])
    v = mesh.vertices
    amp = v[:, 0] * 10.0
    amp[0] = np.nan
    scanned = v[:, 0] > -0.1
    buf = io.BytesIO()
    t = np.linspace(0, 20e-6, 50)
    np.savez(
        buf,
        amplitude=amp,
        friction=np.full(len(v), 0.2),
        scanned=scanned,
        ascan=np.tile(np.sin(t * 1e6), (len(v), 1)),
        ascan_t=t,
        units=np.array(json.dumps({"amplitude": "dB", "friction": "μ"})),
    )
    return mesh.export(file_type="ply"), buf.getvalue()


def test_twin_layers_colours_and_pick() -> None:
    mesh_bytes, layers = _twin_files()
    twin = twin_from_npz(mesh_bytes, layers)
    assert set(twin.layers) == {"amplitude", "friction"}
    colours, (lo, hi) = twin.colours("amplitude", show_unscanned=False)
    assert (lo, hi) == pytest.approx((-2.0, 2.0))
    assert tuple(colours[0]) == (128, 128, 128)  # NaN
    with_gaps, _ = twin.colours("amplitude", show_unscanned=True)
    assert twin.scanned is not None
    assert np.all(with_gaps[~twin.scanned] == UNSCANNED_RGB)
    assert not np.any(np.all(with_gaps[twin.scanned] == UNSCANNED_RGB, axis=1))
    # A ray straight down onto the +x half hits the top face at z = 0.01.
    info = twin.pick(np.array([0.15, 0.1, 1.0]), np.array([0.0, 0.0, -1.0]))
    assert info is not None and "0.010" in info.markdown and "friction: 0.2" in info.markdown
    assert info.ascan is not None and info.ascan[0][-1] == pytest.approx(20.0)
    assert twin.pick(np.array([2.0, 2.0, 1.0]), np.array([0.0, 0.0, -1.0])) is None
