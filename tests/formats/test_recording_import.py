"""Importing a ROS 2 RealSense recording as a capture (``backend.formats.recording_import``).

The recordings are made here from a simulated ``hull_section`` capture: the colour, the
colour-aligned depth (16UC1 in mm, as the RealSense ROS 2 wrapper publishes it, or 32FC1 in
m) and the colour camera info, written with rosbags' writer under the wrapper's topic
names. The imported capture must be the simulated one (depth to the 16UC1 quantisation) and
plan like it; broken recordings must fail with a message naming the problem and leave no
folder behind.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

sim_capture = pytest.importorskip("sim.capture")

from rosbags.typesys import Stores, get_typestore  # noqa: E402

from backend.formats.recording import (  # noqa: E402
    RecordingError,
    RecordingTopics,
    read_recording,
)
from backend.formats.recording_import import (  # noqa: E402
    import_recording,
    parse_robot_pose,
)
from backend.perception import Capture, load_capture  # noqa: E402
from backend.perception.roi import Roi, rectangle  # noqa: E402
from backend.planning import make_plan  # noqa: E402
from tests.formats.recording_helpers import (  # noqa: E402
    DISTORTION,
    PERIOD_NS,
    T0_NS,
    pose_json,
    write_recording,
)


@dataclass(frozen=True)
class Original:
    capture: Capture
    folder: Path


@pytest.fixture(scope="module")
def original(tmp_path_factory: pytest.TempPathFactory) -> Original:
    folder = tmp_path_factory.mktemp("simulated") / "capture"
    sim_capture.write_capture(sim_capture.capture_station("hull_section", 0), folder)
    return Original(load_capture(folder), folder)


def test_imported_capture_is_the_simulated_one_and_plans_like_it(
    original: Original, tmp_path: Path
) -> None:
    cap = original.capture
    bag = write_recording(tmp_path / "rec", cap)
    out = import_recording(bag, parse_robot_pose(pose_json(cap, "path")), tmp_path / "imported")
    got = load_capture(out)
    # the first complete pair is the second colour frame (the first has no depth)
    assert got.meta["stamp_s"] == pytest.approx((T0_NS + PERIOD_NS) / 1e9, abs=1e-9)
    assert got.meta["distortion_model"] == "plumb_bob"
    assert tuple(got.meta["distortion_coeffs"]) == DISTORTION
    np.testing.assert_array_equal(got.rgb, cap.rgb)
    np.testing.assert_array_equal(got.intrinsics.K, cap.intrinsics.K)
    valid = cap.depth_m > 0
    np.testing.assert_array_equal(got.depth_m > 0, valid)
    err = np.abs(got.depth_m[valid].astype(np.float64) - cap.depth_m[valid])
    print(f"depth error after 16UC1 [mm]: max {err.max() * 1e3:.4f}")
    assert err.max() <= 0.5e-3 + 1e-6  # 16UC1 rounds to the mm; mm are whole 0.1 mm units
    np.testing.assert_allclose(got.T_base_camera, cap.T_base_camera, atol=1e-12)
    assert got.T_base_flange is not None and cap.T_base_flange is not None
    np.testing.assert_allclose(got.T_base_flange, cap.T_base_flange, atol=1e-12)
    np.testing.assert_array_equal(got.joint_positions, cap.joint_positions)
    np.testing.assert_array_equal(got.joint_path_to_capture, cap.joint_path_to_capture)

    roi = Roi((rectangle(440, 250, 840, 470),))
    plan_sim, plan_rec = make_plan(cap, roi), make_plan(got, roi)
    a, b = plan_sim.raster.points, plan_rec.raster.points
    assert a.shape == b.shape and len(a) > 100
    gap = np.linalg.norm(a - b, axis=1).max()
    print(f"{len(a)} waypoints, largest gap {gap * 1e3:.4f} mm")
    assert gap < 1e-3  # the acceptance: waypoints within 1 mm
    assert gap < 0.2e-3  # measured 0.07 mm (the depth's 0.5 mm rounding, averaged by the fit)


@pytest.mark.parametrize("form", ["joints", "matrix"])
def test_camera_pose_from_joints_as_the_simulator_computes_it(
    original: Original, tmp_path: Path, form: str
) -> None:
    cap = original.capture
    bag = write_recording(tmp_path / "rec", cap, depth="32FC1", color="bgr8")
    out = import_recording(bag.parent, parse_robot_pose(pose_json(cap, form)), tmp_path / "cap")
    got = load_capture(out)
    np.testing.assert_allclose(got.T_base_camera, cap.T_base_camera, atol=1e-12)
    assert (got.joint_positions is None) == (form == "matrix")
    # bgr8 colour and 32FC1 depth in metres come back as the simulator wrote them
    np.testing.assert_array_equal(got.rgb, cap.rgb)
    for name in ("depth.png",):
        assert (out / name).read_bytes() == (original.folder / name).read_bytes()


def test_a_requested_time_picks_the_nearest_complete_pair(
    original: Original, tmp_path: Path
) -> None:
    cap = original.capture
    bag = write_recording(tmp_path / "rec", cap, depth="32FC1")
    frame = read_recording(bag, time_s=0.06)  # nearest the third frame (66.7 ms)
    assert frame.time_s == pytest.approx(2 * PERIOD_NS / 1e9, abs=1e-9)
    valid = cap.depth_m > 0
    np.testing.assert_allclose(frame.depth_m[valid], cap.depth_m[valid] + np.float32(0.1))
    first = read_recording(bag, time_s=0.0)  # nearest is the first frame, which has no depth
    assert first.time_s == pytest.approx(PERIOD_NS / 1e9, abs=1e-9)
    with pytest.raises(RecordingError, match="lies outside the recording"):
        read_recording(bag, time_s=5.0)
    upper = bag.with_name("REC.DB3")  # the suffix in capitals, as an upload may name it
    upper.write_bytes(bag.read_bytes())
    assert read_recording(upper, time_s=0.06).time_s == frame.time_s


def test_topics_are_found_by_kind_under_other_names(original: Original, tmp_path: Path) -> None:
    cap = original.capture
    ros1 = (
        "/cam/color/image_raw",
        "/cam/aligned_depth_to_color/image_raw",
        "/cam/color/camera_info",
    )
    bag = write_recording(
        tmp_path / "rec",
        cap,
        depth="32FC1",
        topics=ros1,
        unaligned_depth="/cam/depth/image_rect_raw",
    )
    frame = read_recording(bag)
    assert frame.topics == ros1  # the aligned one of the two depth topics
    np.testing.assert_array_equal(frame.depth_m, cap.depth_m)
    named = read_recording(bag, topics=RecordingTopics(depth="/cam/depth/image_rect_raw"))
    assert not named.depth_m.any()


def _no_output(tmp_path: Path, out: Path) -> None:
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec"]  # no temporary folder left


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"depth": None}, "no depth image"),
        ({"info": False}, "no camera_info topic"),
        ({"depth_shape": (360, 640)}, "is not aligned to colour"),
        ({"depth": "mono16"}, "depth encoding 'mono16' is not supported"),
    ],
)
def test_a_broken_recording_names_the_problem_and_writes_nothing(
    original: Original, tmp_path: Path, kwargs: dict[str, Any], message: str
) -> None:
    bag = write_recording(tmp_path / "rec", original.capture, **kwargs)
    out = tmp_path / "imported"
    with pytest.raises(RecordingError, match=message):
        import_recording(bag, parse_robot_pose(pose_json(original.capture, "joints")), out)
    _no_output(tmp_path, out)


def test_an_existing_output_and_bad_inputs_are_refused(original: Original, tmp_path: Path) -> None:
    cap = original.capture
    bag = write_recording(tmp_path / "rec", cap)
    pose = parse_robot_pose(pose_json(cap, "joints"))
    with pytest.raises(RecordingError, match="already exists"):
        import_recording(bag, pose, tmp_path / "rec")
    with pytest.raises(RecordingError, match="no recording at"):
        import_recording(tmp_path / "missing.db3", pose, tmp_path / "out")
    with pytest.raises(RecordingError, match="no depth topic '/nope'"):
        import_recording(bag, pose, tmp_path / "out", topics=RecordingTopics(depth="/nope"))
    _no_output(tmp_path, tmp_path / "out")
    for bad in ("[1, 2, 3]", '{"joint_positions": [0,0,0,0,0,0], "T_base_camera": []}', "{"):
        with pytest.raises(RecordingError, match="robot pose"):
            parse_robot_pose(bad)
    with pytest.raises(RecordingError, match="elbow_joint = 4 rad lies outside"):
        parse_robot_pose("[0, -1.5, 4, 0, 0, 0]")


def test_a_converted_ros1_recording_is_decoded_by_its_own_definitions(tmp_path: Path) -> None:
    """A ROS 1 wrapper recording converted by rosbags' converter (which keeps the ROS 1
    definitions, CameraInfo's ``K`` and ``D``) reads like a ROS 2 one."""
    from rosbags.convert import convert
    from rosbags.rosbag1 import Writer as Writer1

    ts1 = get_typestore(Stores.ROS1_NOETIC)
    T = ts1.types
    rng = np.random.default_rng(5)
    h, w = 6, 8
    rgb = rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8)
    mm = rng.integers(0, 6000, size=(h, w), dtype=np.uint16)
    K = np.array([[10.0, 0, 3.5], [0, 11.0, 2.5], [0, 0, 1]])
    stamp = T["builtin_interfaces/msg/Time"](sec=1_700_000_000, nanosec=5)
    header = T["std_msgs/msg/Header"](seq=41, stamp=stamp, frame_id="camera_color_optical_frame")
    image = "sensor_msgs/msg/Image"

    def img(a: np.ndarray, enc: str) -> bytes:
        data = a.view(np.uint8).reshape(-1)
        msg = T[image](header, h, w, enc, 0, data.size // h, data)
        return bytes(ts1.serialize_ros1(msg, image))

    info = T["sensor_msgs/msg/CameraInfo"](
        header, h, w, "plumb_bob", np.array([0.1, -0.2, 0, 0, 0.3]), K.reshape(-1),
        np.eye(3).reshape(-1), np.zeros(12), 0, 0,
        T["sensor_msgs/msg/RegionOfInterest"](0, 0, 0, 0, False),
    )  # fmt: skip
    src = tmp_path / "rec.bag"
    with Writer1(src) as wr:
        topics = ("/camera/color/image_raw", "/camera/aligned_depth_to_color/image_raw")
        c_rgb, c_depth = (wr.add_connection(t, image, typestore=ts1) for t in topics)
        c_info = wr.add_connection(
            "/camera/color/camera_info", "sensor_msgs/msg/CameraInfo", typestore=ts1
        )
        wr.write(c_rgb, 10**18, img(rgb, "rgb8"))
        wr.write(c_depth, 10**18, img(mm, "16UC1"))
        wr.write(c_info, 10**18, ts1.serialize_ros1(info, "sensor_msgs/msg/CameraInfo"))
    dst = tmp_path / "rec"
    convert([src], dst, "sqlite3", 8, None, "file", None, None, [], [], [], [])
    frame = read_recording(dst / "rec.db3")
    np.testing.assert_array_equal(frame.rgb, rgb)
    np.testing.assert_array_equal(frame.depth_m, (mm * 0.001).astype(np.float32))
    np.testing.assert_array_equal(frame.intrinsics.K, K)
    assert frame.distortion_coeffs == (0.1, -0.2, 0.0, 0.0, 0.3)
    assert frame.stamp_s == pytest.approx(1_700_000_000 + 5e-9, abs=1e-9)
