"""Calibration errors of simulated captures, and code shots for stitching."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from backend.core.transforms import invert_T
from sim.capture import (
    EXACT,
    REALISTIC,
    CaptureErrors,
    capture_marker,
    capture_station,
    marker_center,
    read_capture,
    write_capture,
)
from sim.errors import SimError
from sim.scene import load_scene
from sim.world import World, build_world

CODE = "hullscan:hull_section:M2"


@pytest.fixture(scope="module")
def world() -> World:
    return build_world(load_scene("hull_section"))


def test_the_mount_offset_is_one_per_scene_with_the_stated_size() -> None:
    a, b = REALISTIC.mount_offset(0), REALISTIC.mount_offset(0)
    np.testing.assert_array_equal(a, b)
    assert np.linalg.norm(a[:3, 3]) == pytest.approx(0.001, abs=1e-12)
    angle = np.arccos((np.trace(a[:3, :3]) - 1) / 2)
    assert angle == pytest.approx(np.radians(0.2), abs=1e-9)
    assert not np.allclose(REALISTIC.mount_offset(1), a)
    np.testing.assert_array_equal(EXACT.mount_offset(0), np.eye(4))


def test_a_realistic_capture_keeps_the_nominal_pose_and_records_the_truth(
    world: World, tmp_path: Path
) -> None:
    exact = capture_station(world, 1, seed=3)
    real = capture_station(world, 1, seed=3, errors=REALISTIC)
    np.testing.assert_allclose(real.T_base_camera, exact.T_base_camera, atol=1e-12)
    assert real.T_base_camera_true is not None and exact.T_base_camera_true is None
    off = invert_T(real.T_base_camera) @ real.T_base_camera_true
    np.testing.assert_allclose(off, REALISTIC.mount_offset(world.scene.camera.seed), atol=1e-9)
    assert real.depth_scale_factor != 1.0 and abs(real.depth_scale_factor - 1) < 0.03
    # The same capture with the mount error alone renders the same frame: the depth differs
    # by the factor exactly.
    mount = CaptureErrors(mount_m=REALISTIC.mount_m, mount_rad=REALISTIC.mount_rad)
    plain = capture_station(world, 1, seed=3, errors=mount)
    assert plain.depth_scale_factor == 1.0
    np.testing.assert_array_equal(real.depth_m, plain.depth_m * np.float32(real.depth_scale_factor))
    back = read_capture(write_capture(real, tmp_path / "c"))
    np.testing.assert_allclose(back.T_base_camera_true, real.T_base_camera_true)
    assert back.depth_scale_factor == pytest.approx(real.depth_scale_factor)


def test_a_code_shot_looks_at_the_code_face_on_from_half_a_metre(world: World) -> None:
    cap = capture_marker(world, 0, CODE)
    centre = marker_center(world, 0, CODE)
    to_code = centre - cap.T_base_camera[:3, 3]
    # the aim is off by ~1 cm (the code's place in the work-area capture), not more
    assert np.linalg.norm(to_code) == pytest.approx(0.5, abs=0.04)
    axis = cap.T_base_camera[:3, 2]
    cos = float(axis @ to_code / np.linalg.norm(to_code))
    assert cos > np.cos(np.radians(5.0))
    m = next(m for m in cap.markers_base if m.payload == CODE)
    n = np.cross(m.corners_cell[1] - m.corners_cell[0], m.corners_cell[3] - m.corners_cell[0])
    assert abs(float(axis @ n / np.linalg.norm(n))) > np.cos(np.radians(12.0))  # face-on


def _camera_in_code(world: World, cap: Any, payload: str) -> np.ndarray:
    """The camera's rotation (3, 3) in the code's frame (x along its top edge, z its normal)."""
    m = next(m for m in cap.markers_base if m.payload == payload)
    c = m.corners_cell  # in the station's base frame here
    x = (c[1] - c[0]) / np.linalg.norm(c[1] - c[0])
    y = c[3] - c[0] - (c[3] - c[0]) @ x * x
    y /= np.linalg.norm(y)
    R_base_code = np.column_stack([x, y, np.cross(x, y)])
    return np.asarray(R_base_code.T @ cap.T_base_camera[:3, :3])


def test_code_shots_matched_across_stations_face_the_code_the_same_way(world: World) -> None:
    from backend.core.transforms import so3_log

    code = "hullscan:hull_section:M3"  # seen from stations 0, 1 and 2

    def mismatch(match: list[int]) -> list[float]:
        R = [
            _camera_in_code(
                world, capture_marker(world, k, code, seed=k, match_stations=match), code
            )
            for k in range(3)
        ]
        return [float(np.linalg.norm(so3_log(R[a].T @ R[b]))) for a, b in ((0, 1), (0, 2), (1, 2))]

    matched, alone = mismatch([0, 1, 2]), mismatch([])
    # measured: matched 0.523 / 0.005 / 0.524 rad (station 1's aim puts the shared 60° roll
    # out of its reach: it takes the nearest roll, one 30° step off), unmatched 1.047 /
    # 1.047 / 0.017 (station 0 rolls by 60°); the rest is the aim's ~1 cm on a curved hull
    assert max(matched) < 0.53, matched
    assert sum(matched) < 0.6 * sum(alone), (matched, alone)


def test_an_unknown_code_is_named(world: World) -> None:
    with pytest.raises(SimError, match=r"no code 'nope'.*M1"):
        capture_marker(world, 0, "nope")


def test_the_cli_takes_a_code_shot_with_realistic_errors(tmp_path: Path) -> None:
    from sim.cli import app

    out = tmp_path / "shot"
    args = ["capture", "--scene", "hull_section", "--station", "1", "--marker", CODE]
    res = CliRunner().invoke(app, [*args, "--errors", "realistic", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert (out / "truth" / "camera.json").is_file()
    bad = CliRunner().invoke(app, [*args, "--errors", "wild", "--out", str(out)])
    assert bad.exit_code == 2 and "exact, realistic" in bad.output
    both = CliRunner().invoke(app, [*args, "--look-at", "0.5", "0", "0", "--out", str(out)])
    assert both.exit_code == 2 and "exclude each other" in both.output
