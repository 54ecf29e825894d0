"""Hand-eye calibration against the simulator's true camera mount.

The simulated D415 sits on a seeded true mount a few millimetres and under a degree off
the nominal calibration; the robot (analytic IK, then forward kinematics) shows it a
board of six QR codes on the CFRP plate from eight directions; the images are the
simulator's ray-cast renders and the codes are read by ``decode_markers``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from backend.core.transforms import so3_log
from backend.perception.handeye import (
    CalibrationError,
    HandEyeView,
    calibrate_hand_eye,
    write_tool_calibration,
)
from backend.robot import load_tool_calibration
from sim.camera import (
    board_scene,
    board_view_poses,
    capture_frame,
    spec_from_scene,
    true_camera_tool,
)
from sim.scene import load_scene
from sim.world import World, build_world

STATION = 0
BOARD_CENTRE_PART = np.array([-0.3, -0.2, 0.0])


def board_world() -> World:
    """The CFRP plate with a 3 × 2 board of 80 mm codes in front of station 0."""
    return build_world(board_scene(load_scene("cfrp_plate"), BOARD_CENTRE_PART))


def board_target(world: World) -> dict[str, np.ndarray]:
    """Board layout: each code's corners in the part frame (the board's frame) [m]."""
    return {m.payload: m.corners_part for m in world.part.markers}


def flange_poses(
    world: World, X_nominal: np.ndarray, rng: np.random.Generator, n: int
) -> np.ndarray:
    return board_view_poses(world, STATION, X_nominal, BOARD_CENTRE_PART, rng, count=n)


def views_of(world: World, X_true: np.ndarray, T_bf: np.ndarray, seed: int) -> list[HandEyeView]:
    spec = spec_from_scene(world)
    rng = np.random.default_rng(seed)
    out = []
    for k, T in enumerate(T_bf):
        frame = capture_frame(world, STATION, T @ X_true, rng, spec)
        out.append(HandEyeView(f"view_{k}", T, frame.rgb, frame.intrinsics.K))
    return out


@pytest.mark.parametrize("seed", [3, 11])
def test_recovers_true_camera_mount(seed: int, tmp_path: Path) -> None:
    nominal = load_tool_calibration("cw_probe")
    truth = true_camera_tool(nominal, np.random.default_rng(seed))
    world = board_world()
    T_bf = flange_poses(world, nominal.T_flange_camera, np.random.default_rng(seed + 100), 8)
    views = views_of(world, truth.T_flange_camera, T_bf, seed)
    res = calibrate_hand_eye(views, board_target(world))

    X, X_true = res.T_flange_camera, truth.T_flange_camera
    dt = np.linalg.norm(X[:3, 3] - X_true[:3, 3])
    dr = np.degrees(np.linalg.norm(so3_log(X[:3, :3].T @ X_true[:3, :3])))
    d0 = np.linalg.norm(nominal.T_flange_camera[:3, 3] - X_true[:3, 3])
    print(
        f"seed {seed}: {dt * 1e3:.3f} mm, {dr:.4f} deg (nominal off by {d0 * 1e3:.2f} mm); "
        f"residuals {res.residuals}, reprojection {res.reprojection_rms_px:.3f} px"
    )
    assert d0 > 0.002
    # acceptance: 1 mm / 0.2°; measured ≤ 0.168 mm / ≤ 0.020° over seeds 1-11 (11 the worst)
    assert dt < 0.25e-3
    assert dr < 0.03
    assert set(res.residuals) == {"tsai", "park", "daniilidis", "refined"}

    out = write_tool_calibration("cw_probe", tmp_path / "tool.yaml", T_flange_camera=X)
    loaded = load_tool_calibration(out)
    np.testing.assert_allclose(loaded.T_flange_camera, X, atol=1e-9)
    np.testing.assert_allclose(loaded.T_flange_laser, nominal.T_flange_laser, atol=1e-12)


def test_too_few_views_write_nothing(tmp_path: Path) -> None:
    nominal = load_tool_calibration("cw_probe")
    world = board_world()
    T_bf = flange_poses(world, nominal.T_flange_camera, np.random.default_rng(1), 2)
    views = [
        HandEyeView(f"v{k}", T, np.zeros((720, 1280, 3), np.uint8), np.eye(3))
        for k, T in enumerate(T_bf)
    ]
    with pytest.raises(CalibrationError, match="at least 3 views; got 2"):
        calibrate_hand_eye(views, board_target(world))
    assert not list(tmp_path.iterdir())


def test_degenerate_views() -> None:
    nominal = load_tool_calibration("cw_probe")
    world = board_world()
    T0 = flange_poses(world, nominal.T_flange_camera, np.random.default_rng(2), 1)[0]
    T_bf = np.stack([T0.copy() for _ in range(4)])
    for k in range(4):  # pure translations: no rotation between views
        T_bf[k, :3, 3] += [0.02 * k, -0.01 * k, 0.0]
    blank = np.zeros((720, 1280, 3), np.uint8)
    views = [HandEyeView(f"v{k}", T, blank, np.eye(3)) for k, T in enumerate(T_bf)]
    with pytest.raises(CalibrationError, match=r"degenerate views \(v0, v1, v2, v3\)"):
        calibrate_hand_eye(views, board_target(world))


def test_view_without_target_is_named() -> None:
    nominal = load_tool_calibration("cw_probe")
    world = board_world()
    T_bf = flange_poses(world, nominal.T_flange_camera, np.random.default_rng(4), 3)
    views = views_of(world, nominal.T_flange_camera, T_bf[:2], 0)
    views.append(
        HandEyeView("empty_wall", T_bf[2], np.full((720, 1280, 3), 128, np.uint8), views[0].K)
    )
    with pytest.raises(CalibrationError, match="empty_wall: none of the target's 6 codes"):
        calibrate_hand_eye(views, board_target(world))
