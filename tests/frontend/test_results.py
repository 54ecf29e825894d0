"""Plan documents, TCP traces and twins as the page draws them."""

from __future__ import annotations

import io

import numpy as np
import pytest
import trimesh

from backend.ndt import SCALES, colormap
from backend.robot import fk, load_tool_calibration
from frontend.viewer._results import (
    UNSCANNED_RGB,
    plan_from_document,
    tcp_positions,
    twin_from_ply,
)
from frontend.viewer.errors import ViewerError
from tests.formats.support import tiny_plan_document


def test_plan_document_to_view() -> None:
    q0 = [0.1, -1.2, 1.3, -1.6, -1.5, 0.2]
    approach = {
        "path": [[0.0] * 6, q0],
        "times": [0.0, 2.5],
        "used_rrt": False,
        "duration_s": 2.5,
        "length_rad": 2.0,
        "checked_resolution_rad": 0.01,
        "standoff_m": 0.05,
    }
    rejected = {
        "index": 7,
        "p": [0.6, 0.1, 0.1],
        "segment": 0,
        "reason": "collision",
        "detail": "x",
    }
    doc = tiny_plan_document(
        [[0.5, 0.0, 0.1], [0.52, 0.0, 0.1]],
        [q0, [0.0] * 6],
        strategy="longest",
        approach=approach,
        rejected=[rejected],
    )
    v = plan_from_document("p1", doc)
    assert v.points.shape == (2, 3) and v.normals.shape == (2, 3)
    np.testing.assert_allclose(v.rejected, [[0.6, 0.1, 0.1]])
    assert v.q_start is not None
    np.testing.assert_allclose(v.q_start, [0.1, -1.2, 1.3, -1.6, -1.5, 0.2])
    assert "longest" in v.summary and "joint line" in v.summary
    with pytest.raises(ViewerError, match=r"plan\.json: waypoints"):
        plan_from_document("p2", {**doc, "waypoints": []})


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
    """A twin written the way backend.reconstruction.Twin.export does, plus A-scans."""
    mesh = trimesh.creation.box(extents=[0.4, 0.4, 0.02])
    v = mesh.vertices
    amp = v[:, 0] * 10.0
    amp[0] = np.nan
    m = mesh.copy()
    for k, val in {
        "amplitude": amp,
        "friction": np.full(len(v), 0.2),
        "scanned": (v[:, 0] > -0.1).astype(float),
    }.items():
        m.vertex_attributes[k] = np.asarray(val, dtype=np.float32)
    ply = bytes(m.export(file_type="ply", include_attributes=True))
    T = np.tile(np.eye(4), (3, 1, 1))
    T[:, :3, 3] = [[0.15, 0.1, 0.01], [-0.15, 0.1, 0.01], [0.0, -0.15, 0.01]]
    samples = np.stack([np.full(50, float(i)) for i in range(3)]).astype(np.float32)
    buf = io.BytesIO()
    np.savez(buf, samples=samples, T_base_tcp=T, sample_rate_hz=np.float64(50e6))
    return ply, buf.getvalue()


def test_twin_layers_colours_and_pick() -> None:
    ply, ascans = _twin_files()
    twin = twin_from_ply(ply, ascans)
    twin.prepare_picking()  # what the page does on load; picks below must be unaffected
    assert set(twin.layers) == {"amplitude", "friction"}
    assert twin.scanned is not None and twin.scanned.sum() == 4  # the +x face corners
    colours, (lo, hi) = twin.colours("amplitude", show_unscanned=False)
    # the fixed, documented scale of the map kind (as the C-scan PNGs), not the data's spread
    assert (lo, hi) == SCALES["amplitude"].range_si == (0.0, 100.0)
    np.testing.assert_array_equal(colours[1:], colormap(twin.values["amplitude"][1:], lo, hi))
    assert np.isnan(twin.values["amplitude"][0]) and tuple(colours[0]) == (128, 128, 128)
    with_gaps, _ = twin.colours("amplitude", show_unscanned=True)
    assert np.all(with_gaps[~twin.scanned] == UNSCANNED_RGB)
    assert not np.any(np.all(with_gaps[twin.scanned] == UNSCANNED_RGB, axis=1))
    # A ray straight down onto the top face at (0.15, 0.1) hits z = 0.01; the nearest
    # A-scan was fired there (index 0, samples all 0), 50 samples at 50 MHz → 0.98 µs.
    info = twin.pick(np.array([0.15, 0.1, 1.0]), np.array([0.0, 0.0, -1.0]))
    assert info is not None and "0.010" in info.markdown and "friction: 0.2" in info.markdown
    assert "A-scan 0, fired 0.0 mm away" in info.markdown
    assert info.ascan is not None
    assert info.ascan[0][-1] == pytest.approx(49 / 50e6 * 1e6)
    assert np.all(info.ascan[1] == 0.0)
    far = twin.pick(np.array([0.0, -0.15, 1.0]), np.array([0.0, 0.0, -1.0]))
    assert far is not None and far.ascan is not None and np.all(far.ascan[1] == 2.0)
    assert twin.pick(np.array([2.0, 2.0, 1.0]), np.array([0.0, 0.0, -1.0])) is None
