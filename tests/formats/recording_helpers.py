"""Synthetic ROS 2 recordings of a RealSense camera, written with rosbags from a capture.

A recording holds the RealSense ROS 2 wrapper's topics: the colour image, the colour-aligned
depth (16UC1 in mm as the wrapper publishes it, or 32FC1 in m) and the colour camera info.
Used by the importer's, the upload route's and the CLI's tests.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag2 import Writer
from rosbags.typesys import Stores, get_typestore

from backend.formats import DEFAULT_TOPICS
from backend.perception import Capture

TS = get_typestore(Stores.ROS2_HUMBLE)
T0_NS = 1_700_000_000_000_000_000  # the camera's clock at the first frame
PERIOD_NS = 33_333_333  # 30 Hz
DISTORTION = (0.0123, -0.0456, 0.0007, -0.0008, 0.0009)
IMAGE = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"


def _header(stamp_ns: int) -> Any:
    Time = TS.types["builtin_interfaces/msg/Time"]
    Header = TS.types["std_msgs/msg/Header"]
    sec, nsec = divmod(stamp_ns, 1_000_000_000)
    return Header(stamp=Time(sec=sec, nanosec=nsec), frame_id="camera_color_optical_frame")


def _image(stamp_ns: int, img: np.ndarray, encoding: str) -> Any:
    h, w = img.shape[:2]
    data = np.ascontiguousarray(img).view(np.uint8).reshape(-1)
    return TS.types[IMAGE](
        header=_header(stamp_ns),
        height=h,
        width=w,
        encoding=encoding,
        is_bigendian=0,
        step=data.size // h,
        data=data,
    )


def _info(stamp_ns: int, K: np.ndarray, w: int, h: int) -> Any:
    P = np.zeros((3, 4))
    P[:, :3] = K
    return TS.types[CAMERA_INFO](
        header=_header(stamp_ns),
        height=h,
        width=w,
        distortion_model="plumb_bob",
        d=np.array(DISTORTION),
        k=K.reshape(-1).astype(np.float64),
        r=np.eye(3).reshape(-1),
        p=P.reshape(-1),
        binning_x=0,
        binning_y=0,
        roi=TS.types["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        ),
    )


def depth_message_array(depth_m: np.ndarray, encoding: str) -> np.ndarray:
    """Depth [m] as the values of a depth message: uint16 mm (16UC1) or float32 m."""
    if encoding == "16UC1":
        return np.rint(depth_m.astype(np.float64) * 1000.0).astype(np.uint16)
    return depth_m.astype(np.float32)


def write_recording(
    folder: Path,
    cap: Capture,
    *,
    depth: str | None = "16UC1",
    info: bool = True,
    color: str = "rgb8",
    depth_shape: tuple[int, int] | None = None,
    topics: tuple[str, str, str] = DEFAULT_TOPICS,
    unaligned_depth: str | None = None,
) -> Path:
    """A recording of three colour frames: the first without a depth frame (depth starts
    a frame later), the second ``cap``, the third ``cap`` with its depth 0.1 m farther;
    with ``unaligned_depth`` also a depth topic of that name holding zeros (an unaligned
    depth stream). Returns the ``.db3`` file."""
    with Writer(folder, version=8) as w:
        c_color = w.add_connection(topics[0], IMAGE, typestore=TS)
        c_depth = None if depth is None else w.add_connection(topics[1], IMAGE, typestore=TS)
        c_info = w.add_connection(topics[2], CAMERA_INFO, typestore=TS) if info else None
        if unaligned_depth is not None:
            c_raw = w.add_connection(unaligned_depth, IMAGE, typestore=TS)
            zeros = _image(T0_NS, np.zeros(cap.depth_m.shape, np.uint16), "16UC1")
            w.write(c_raw, T0_NS, TS.serialize_cdr(zeros, IMAGE))
        rgb = cap.rgb if color == "rgb8" else cap.rgb[:, :, ::-1]
        for i in range(3):
            stamp = T0_NS + i * PERIOD_NS
            rec = stamp + 5_000_000  # recorded 5 ms after the exposure
            w.write(c_color, rec, TS.serialize_cdr(_image(stamp, rgb, color), IMAGE))
            if c_info is not None:
                msg = _info(stamp, cap.intrinsics.K, cap.intrinsics.width, cap.intrinsics.height)
                w.write(c_info, rec, TS.serialize_cdr(msg, CAMERA_INFO))
            if c_depth is not None and depth is not None and i > 0:
                d = cap.depth_m + np.float32(0.1) * (cap.depth_m > 0) * (i == 2)
                if depth_shape is not None:
                    d = d[: depth_shape[0], : depth_shape[1]]
                msg = _image(stamp, depth_message_array(d, depth), depth)
                w.write(c_depth, rec + 2_000_000, TS.serialize_cdr(msg, IMAGE))
    return folder / f"{folder.name}.db3"


def pose_json(cap: Capture, form: str) -> str:
    """The robot pose of ``cap`` as JSON: ``joints`` (6 angles), ``matrix``
    (``T_base_camera``) or ``path`` (joints and the path taken to them)."""
    assert cap.joint_positions is not None and cap.joint_path_to_capture is not None
    if form == "joints":
        return json.dumps(cap.joint_positions.tolist())
    if form == "matrix":
        return json.dumps(cap.T_base_camera.tolist())
    return json.dumps(
        {
            "joint_positions": cap.joint_positions.tolist(),
            "joint_path_to_capture": cap.joint_path_to_capture.tolist(),
        }
    )
