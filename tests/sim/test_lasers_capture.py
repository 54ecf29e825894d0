"""Lasers (window and accuracy) and station captures (IK/FK, files, truth vs image)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from backend.core.transforms import invert_T, make_T, transform_points
from backend.robot import fk, ik_flange, load_tool_calibration
from sim.capture import capture_station, project_points, read_capture, write_capture
from sim.lasers import SimLaserArray, cast_lasers
from sim.scene import load_scene
from sim.world import build_world

TOOL = load_tool_calibration("cw_probe")


@pytest.fixture(scope="module")
def plate_world():  # type: ignore[no-untyped-def]
    return build_world(load_scene("holed_plate"))


def _flange_above(world, gap_m: float) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Flange pose with the tool pointing down and the lasers ``gap_m`` above the plate."""
    z_top = world.T_cell_part[2, 3]
    laser_z = TOOL.T_flange_laser[0, 2, 3]
    R = np.diag([1.0, -1.0, -1.0])  # flange z down
    return make_T(R, [-0.2, -0.25, z_top + laser_z + gap_m])


@pytest.mark.parametrize(
    ("gap", "valid"), [(0.030, True), (0.026, True), (0.0345, True), (0.024, False), (0.036, False)]
)
def test_laser_window(plate_world, gap: float, valid: bool) -> None:  # type: ignore[no-untyped-def]
    r = cast_lasers(
        plate_world,
        _flange_above(plate_world, gap),
        TOOL.T_flange_laser,
        TOOL.T_flange_tcp,
        np.random.default_rng(0),
    )
    assert r.valid.tolist() == [valid] * 3
    if valid:
        np.testing.assert_allclose(r.distances_m, gap, atol=6e-5)
    else:
        assert np.all(np.isnan(r.points_tcp))


def test_laser_accuracy_and_points(plate_world) -> None:  # type: ignore[no-untyped-def]
    T = _flange_above(plate_world, 0.030)
    world = plate_world
    lasers = SimLaserArray(
        world, 0, TOOL, lambda: world.T_base_cell(0) @ T, np.random.default_rng(1)
    )
    reads = np.stack([lasers.read().distances_m for _ in range(400)])
    assert reads.std() == pytest.approx(1e-5, rel=0.15)
    assert abs(reads.mean() - 0.030) < 3e-6
    pts = lasers.read().points_tcp  # on the contact plane: tcp z ≈ 0 when lasers read 30 mm
    np.testing.assert_allclose(pts[:, 2], 0.0, atol=6e-5)


@pytest.fixture(scope="module")
def hull_capture():  # type: ignore[no-untyped-def]
    return capture_station("hull_section", 1, seed=3)


def test_capture_pose_is_reachable_and_consistent(hull_capture) -> None:  # type: ignore[no-untyped-def]
    c = hull_capture
    np.testing.assert_allclose(fk(c.joint_positions)[0], c.T_base_flange, atol=1e-12)
    np.testing.assert_allclose(c.T_base_flange @ TOOL.T_flange_camera, c.T_base_camera, atol=1e-9)
    target = transform_points(invert_T(c.T_base_camera), c.part_base.vertices)
    depth = c.depth_m[360, 640]
    assert 0.6 < depth < 0.8  # default stand-off 0.7 m
    # what the camera sees lies beyond the D415's 0.3 m minimum range (the hull may reach
    # beside the camera, out of view, on a tilted view under its overhang)
    uvw = target @ c.K.T
    ahead = uvw[:, 2] > 1e-6
    uv = uvw[ahead, :2] / uvw[ahead, 2:]
    seen = (uv[:, 0] >= 0) & (uv[:, 0] < c.width) & (uv[:, 1] >= 0) & (uv[:, 1] < c.height)
    assert seen.sum() > 1000 and np.min(target[ahead][seen, 2]) > 0.3
    assert np.min(np.linalg.norm(target, axis=1)) > 0.3


def test_capture_round_trip_and_perception_loader(hull_capture, tmp_path) -> None:  # type: ignore[no-untyped-def]
    from backend.perception.capture import load_capture

    write_capture(hull_capture, tmp_path)
    back = read_capture(tmp_path)
    assert np.array_equal(back.rgb, hull_capture.rgb)
    valid = hull_capture.depth_m > 0
    assert np.array_equal(back.depth_m > 0, valid)
    assert np.abs(back.depth_m[valid] - hull_capture.depth_m[valid]).max() <= 0.5e-4 + 1e-7
    np.testing.assert_allclose(back.T_base_camera, hull_capture.T_base_camera)
    np.testing.assert_allclose(back.joint_positions, hull_capture.joint_positions)
    assert back.part_base is not None and hull_capture.part_base is not None
    np.testing.assert_allclose(back.part_base.vertices, hull_capture.part_base.vertices, atol=1e-6)
    assert [m.payload for m in back.markers_base] == [m.payload for m in hull_capture.markers_base]
    other = load_capture(tmp_path)
    assert other.depth_scale == 1e-4 and other.meta["scene"] == "hull_section"
    # the path to the capture: written, read back by both readers, ending at the capture
    path = hull_capture.joint_path_to_capture
    assert path is not None and len(path) >= 2
    assert other.joint_path_to_capture is not None
    np.testing.assert_array_equal(back.joint_path_to_capture, path)
    np.testing.assert_array_equal(other.joint_path_to_capture, path)
    np.testing.assert_array_equal(other.joint_path_to_capture[-1], other.joint_positions)


def test_truth_agrees_with_the_image(hull_capture) -> None:  # type: ignore[no-untyped-def]
    c = hull_capture
    # The rendered depth equals the true mesh depth along the pixel rays (within noise).
    import open3d as o3d

    K = c.K
    vs, us = np.mgrid[100:700:50, 100:1200:50]
    rays = np.stack(
        [(us - K[0, 2]) / K[0, 0], (vs - K[1, 2]) / K[1, 1], np.ones_like(us, float)], -1
    ).reshape(-1, 3)
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    R, o = c.T_base_camera[:3, :3], c.T_base_camera[:3, 3]
    d = rays @ R.T
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor.from_numpy(np.ascontiguousarray(c.part_base.vertices, dtype=np.float32)),
        o3d.core.Tensor.from_numpy(np.ascontiguousarray(c.part_base.faces, dtype=np.uint32)),
    )
    cast = np.concatenate([np.broadcast_to(o, d.shape), d], axis=1).astype(np.float32)
    t = scene.cast_rays(o3d.core.Tensor.from_numpy(cast))["t_hit"].numpy().astype(np.float64)
    idx = np.flatnonzero(np.isfinite(t))
    locs = o + t[idx, None] * d[idx]
    z_true = ((locs - o) @ R)[:, 2]
    z_img = c.depth_m[vs.ravel()[idx], us.ravel()[idx]]
    ok = z_img > 0
    assert ok.sum() > 100
    assert np.abs(z_img[ok] - z_true[ok]).max() < 5e-3
    # Markers: decoded corners land on the projected true corners.
    ok, texts, pts, _ = cv2.QRCodeDetector().detectAndDecodeMulti(c.rgb)
    assert ok
    truth = {m.payload: m.corners_cell for m in c.markers_base}
    for text, p in zip(texts, pts, strict=True):
        if text:
            assert np.abs(project_points(c.K, c.T_base_camera, truth[text]) - p).max() < 4.0


def test_hull_stations_reach_their_region() -> None:
    """Each station's UR10e reaches a 1.0 × 0.5 m patch of hull side with the probe normal."""
    world = build_world(load_scene("hull_section"))
    part = world.part
    for k, st in enumerate(world.scene.stations):
        assert st.look_at is not None
        centre = part.frame_at(st.look_at)
        a, b = np.meshgrid(np.linspace(-0.5, 0.5, 5), np.linspace(-0.25, 0.25, 3))
        T_base_part = world.T_base_cell(k) @ world.T_cell_part
        poses = []
        for p in part.lift(centre, np.column_stack([a.ravel(), b.ravel()])):
            f = part.frame_at(p)
            R = f[:3, :3] @ np.diag([1.0, -1.0, -1.0])  # tool z into the part
            poses.append(T_base_part @ make_T(R, p))
        res = ik_flange(np.stack(poses) @ invert_T(TOOL.T_flange_tcp))
        assert np.all(res.valid.any(axis=1)), f"station {k}: unreachable points"


def test_cli_scenes_and_capture(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from typer.testing import CliRunner

    from backend.cli.main import app

    runner = CliRunner()
    out = runner.invoke(app, ["sim", "scenes"])
    assert out.exit_code == 0 and "hull_section" in out.stdout.split()
    out = runner.invoke(
        app,
        [
            "sim",
            "capture",
            "--scene",
            "cfrp_plate",
            "--station",
            "1",
            "--out",
            str(tmp_path),
            "--look-at",
            "0.9",
            "0.1",
            "0.0",
            "--distance",
            "0.55",
            "--seed",
            "2",
        ],
    )
    assert out.exit_code == 0, out.output
    for f in ("rgb.png", "depth.png", "camera.json", "truth/part_base.ply", "truth/markers.json"):
        assert (tmp_path / f).exists()
    bad = runner.invoke(
        app, ["sim", "capture", "--scene", "cfrp_plate", "--station", "7", "--out", str(tmp_path)]
    )
    assert bad.exit_code == 2 and "station must be in 0..1" in bad.output
