"""ROS 2 recordings of a RealSense camera: one aligned colour + depth frame from a ``.db3``.

A rosbag2 recording (SQLite3 storage, ``ros2 bag record`` of the RealSense ROS 2 wrapper)
holds ``sensor_msgs/msg/Image`` colour and colour-aligned depth topics and the colour
``sensor_msgs/msg/CameraInfo``. :func:`read_recording` picks one colour frame and the depth
frame of the same time and decodes them with ``rosbags`` (its reader and its type store's
CDR deserialisation): colour ``rgb8``/``bgr8``, depth ``16UC1`` [mm] or ``32FC1`` [m], the
camera matrix and distortion from the camera info. The service reads recordings this way,
without librealsense; :mod:`backend.formats.recording_import` turns the frame into a capture.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from backend.core.arrays import F32, F64, U8
from backend.core.errors import InvalidInputError
from backend.hardware import CameraIntrinsics

IMAGE_TYPE = "sensor_msgs/msg/Image"
INFO_TYPE = "sensor_msgs/msg/CameraInfo"
COLOR_ENCODINGS = ("rgb8", "bgr8")
DEPTH_ENCODINGS = {"16UC1": 0.001, "32FC1": 1.0}
"""Depth encodings and their metres per stored value (the ROS convention: mm or m)."""
MAX_SKEW_S = 0.02
"""Largest difference [s] of the colour and depth header stamps of one pair by default."""


class RecordingError(InvalidInputError):
    """A recording cannot give an aligned colour + depth frame; ``field`` names the part."""


@dataclass(frozen=True)
class RecordingTopics:
    """Topics of one camera in a recording; None: the wrapper's default, else the one topic
    of that kind (an image topic's kind is its first message's encoding).

    Attributes:
        color: Colour image topic (default ``/camera/camera/color/image_raw``).
        depth: Depth aligned to colour (default
            ``/camera/camera/aligned_depth_to_color/image_raw``).
        info: The colour camera info (default ``/camera/camera/color/camera_info``).
    """

    color: str | None = None
    depth: str | None = None
    info: str | None = None


DEFAULT_TOPICS = (
    "/camera/camera/color/image_raw",
    "/camera/camera/aligned_depth_to_color/image_raw",
    "/camera/camera/color/camera_info",
)
"""The RealSense ROS 2 wrapper's colour, aligned-depth and colour-info topics."""


@dataclass(frozen=True)
class RecordedFrame:
    """One colour frame and the colour-aligned depth of the same time.

    Attributes:
        rgb: Colour image (H, W, 3) uint8.
        depth_m: Depth along the optical axis (H, W) float32 [m]; 0 = no data.
        intrinsics: Camera matrix and size of the colour image (shared by the depth).
        distortion_model: The camera info's model (``plumb_bob``, ...; "" if none).
        distortion_coeffs: Its coefficients (e.g. ``k1, k2, t1, t2, k3``).
        stamp_s: The colour image's header stamp [s] (the camera's clock).
        time_s: When it was recorded, from the recording's start [s].
        topics: The colour, depth and info topics read.
    """

    rgb: U8
    depth_m: F32
    intrinsics: CameraIntrinsics
    distortion_model: str
    distortion_coeffs: tuple[float, ...]
    stamp_s: float
    time_s: float
    topics: tuple[str, str, str]


def decode_color(msg: Any) -> U8:
    """The (H, W, 3) RGB image of a ``sensor_msgs/Image`` with encoding rgb8 or bgr8.

    Raises:
        RecordingError: Another encoding, or fewer bytes than the size and row step say.
    """
    if msg.encoding not in COLOR_ENCODINGS:
        raise RecordingError(
            f"colour encoding {msg.encoding!r} is not supported; supported: "
            f"{', '.join(COLOR_ENCODINGS)}",
            field="color.encoding",
        )
    rows = _rows(msg, 3, "color")
    img = rows.reshape(int(msg.height), int(msg.width), 3)
    return np.ascontiguousarray(img[:, :, ::-1] if msg.encoding == "bgr8" else img)


def decode_depth(msg: Any) -> F32:
    """The (H, W) depth [m] float32 of a ``sensor_msgs/Image`` (16UC1 [mm] or 32FC1 [m]).

    Zero, NaN, infinite and negative values (no data) become 0.

    Raises:
        RecordingError: Another encoding (e.g. the SDK's own ``mono16`` device units), or
            fewer bytes than the size and row step say.
    """
    scale = DEPTH_ENCODINGS.get(msg.encoding)
    if scale is None:
        raise RecordingError(
            f"depth encoding {msg.encoding!r} is not supported; supported: "
            f"{', '.join(DEPTH_ENCODINGS)} (16UC1 in mm, 32FC1 in m)",
            field="depth.encoding",
        )
    kind = "u2" if msg.encoding == "16UC1" else "f4"
    dtype = np.dtype((">" if msg.is_bigendian else "<") + kind)
    rows = _rows(msg, dtype.itemsize, "depth")
    values = rows.copy().view(dtype).reshape(int(msg.height), int(msg.width))
    depth = values.astype(np.float64) * scale
    depth[~np.isfinite(depth) | (depth < 0)] = 0.0
    return depth.astype(np.float32)


def _rows(msg: Any, bytes_per_px: int, field: str) -> U8:
    """The image bytes (H, W · bytes_per_px) without the row padding of ``step``."""
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8)
    if h <= 0 or w <= 0 or step < w * bytes_per_px or data.size < h * step:
        raise RecordingError(
            f"{field} image of {w} x {h} px with row step {step} B needs {h * step} B of "
            f"{w * bytes_per_px} B rows, the message holds {data.size} B",
            field=f"{field}.data",
        )
    return data[: h * step].reshape(h, step)[:, : w * bytes_per_px]


def intrinsics_from_info(msg: Any) -> tuple[CameraIntrinsics, str, tuple[float, ...]]:
    """Camera matrix, size and distortion of a ``sensor_msgs/CameraInfo``.

    Raises:
        RecordingError: No calibration in it (zero size or focal length, not finite).
    """
    # a ROS 1 CameraInfo (a converted recording) names them K and D
    K: F64 = np.asarray(msg.k if hasattr(msg, "k") else msg.K, dtype=np.float64).reshape(3, 3)
    d_raw = msg.d if hasattr(msg, "d") else msg.D
    d = tuple(float(v) for v in np.asarray(d_raw, dtype=np.float64))
    w, h = int(msg.width), int(msg.height)
    if w <= 0 or h <= 0 or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise RecordingError(
            f"camera_info holds no intrinsics (size {w} x {h} px, fx={K[0, 0]}, fy={K[1, 1]}); "
            "record the wrapper's color/camera_info topic",
            field="camera_info",
        )
    if not np.allclose(K[2], [0.0, 0.0, 1.0]) or not np.all(np.isfinite(d)):
        raise RecordingError(
            "camera_info K must have last row [0, 0, 1] and finite distortion",
            field="camera_info",
        )
    return CameraIntrinsics(width=w, height=h, K=K), str(msg.distortion_model), d


@contextmanager
def _open(path: Path) -> Iterator[Any]:
    """A rosbag2 reader of a bag directory or a single ``.db3`` file (no metadata.yaml needed)."""
    from rosbags.rosbag2 import Reader, ReaderError
    from rosbags.rosbag2.storage_sqlite3 import Sqlite3Reader

    if not path.exists():
        raise RecordingError(f"no recording at {str(path)!r}", field="recording")
    if path.is_dir():
        reader: Any = Reader(path) if (path / "metadata.yaml").exists() else None
        if reader is None:
            raise RecordingError(
                f"{str(path)!r} is a folder without metadata.yaml; give its .db3 file",
                field="recording",
            )
    elif path.suffix.lower() == ".db3":
        reader = Sqlite3Reader(path)
    else:
        raise RecordingError(
            f"{path.name!r} is not a ROS 2 recording: give a .db3 file or a rosbag2 folder "
            "(convert a .bag first, docs/recordings.md)",
            field="recording",
        )
    try:
        reader.open()
    except ReaderError as exc:
        raise RecordingError(f"cannot read {str(path)!r}: {exc}", field="recording") from None
    try:
        yield reader
    finally:
        reader.close()


def _typestore(connections: list[Any]) -> Any:
    """A type store of the message definitions the recording carries (a converted ROS 1
    recording's, say), and of ROS 2 Humble for types it does not define (Image and
    CameraInfo are the same in every ROS 2 distribution)."""
    from rosbags.interfaces import MessageDefinitionFormat
    from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

    types = dict(get_typestore(Stores.ROS2_HUMBLE).fielddefs)
    for c in connections:
        if c.msgdef.format == MessageDefinitionFormat.MSG and c.msgdef.data:
            types.update(get_types_from_msg(c.msgdef.data, c.msgtype))
        elif c.msgdef.format == MessageDefinitionFormat.IDL and c.msgdef.data:
            types.update(get_types_from_idl(c.msgdef.data))
    store = get_typestore(Stores.EMPTY)
    store.register(types)
    return store


def _stamp_ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _pick_topics(reader: Any, ts: Any, want: RecordingTopics) -> tuple[Any, Any, Any]:
    """The colour, depth and info connections: as named, else the default, else by kind."""
    by_topic = {c.topic: c for c in reader.connections}
    images = sorted(t for t, c in by_topic.items() if c.msgtype == IMAGE_TYPE)
    infos = sorted(t for t, c in by_topic.items() if c.msgtype == INFO_TYPE)

    encodings: dict[str, str] = {}
    for t in images:
        first = next(iter(reader.messages([by_topic[t]])), None)
        if first is not None:
            encodings[t] = ts.deserialize_cdr(first[2], IMAGE_TYPE).encoding

    def choose(kind: str, given: str | None, default: str, candidates: list[str]) -> Any:
        if given is not None:
            if given not in by_topic:
                raise RecordingError(
                    f"no {kind} topic {given!r} in the recording; its {kind} candidates: "
                    f"{candidates or 'none'}",
                    field=f"topics.{kind}",
                )
            return by_topic[given]
        if default in by_topic:
            return by_topic[default]
        if kind == "depth" and len(candidates) > 1:
            candidates = [t for t in candidates if "aligned" in t] or candidates
        if len(candidates) == 1:
            return by_topic[candidates[0]]
        if not candidates:
            what = {"color": "colour image (rgb8/bgr8)", "depth": "depth image (16UC1/32FC1)"}
            sdk = [t for t, e in encodings.items() if e == "mono16"]
            hint = (
                f"; {sdk} hold mono16 device units as the SDK records them, unaligned: "
                "replay such a recording through the RealSense camera's playback"
                if kind == "depth" and sdk
                else ""
            )
            raise RecordingError(
                f"the recording has no {what.get(kind, 'camera_info')} topic (topics: "
                f"{sorted(by_topic) or 'none'}){hint}",
                field=f"topics.{kind}",
            )
        raise RecordingError(
            f"several {kind} topics {candidates}: name the one to read", field=f"topics.{kind}"
        )

    color = choose(
        "color",
        want.color,
        DEFAULT_TOPICS[0],
        [t for t in images if encodings.get(t) in COLOR_ENCODINGS],
    )
    depth = choose(
        "depth",
        want.depth,
        DEFAULT_TOPICS[1],
        [t for t in images if encodings.get(t) in DEPTH_ENCODINGS],
    )
    beside = color.topic.rsplit("/", 1)[0] + "/camera_info"
    info_candidates = [beside] if beside in infos else infos
    info = choose("camera_info", want.info, DEFAULT_TOPICS[2], info_candidates)
    for kind, conn, msgtype in (("color", color, IMAGE_TYPE), ("depth", depth, IMAGE_TYPE)):
        if conn.msgtype != msgtype:
            raise RecordingError(
                f"{kind} topic {conn.topic!r} carries {conn.msgtype}, not {msgtype}",
                field=f"topics.{kind}",
            )
    if info.msgtype != INFO_TYPE:
        raise RecordingError(
            f"camera_info topic {info.topic!r} carries {info.msgtype}, not {INFO_TYPE}",
            field="topics.camera_info",
        )
    return color, depth, info


def _stamps(reader: Any, ts: Any, conn: Any) -> tuple[np.ndarray, np.ndarray]:
    """Recording times and header stamps [ns] of a topic's messages, in recording order."""
    rec, stamp = [], []
    for _, t, raw in reader.messages([conn]):
        rec.append(t)
        stamp.append(_stamp_ns(ts.deserialize_cdr(raw, conn.msgtype)))
    return np.asarray(rec, dtype=np.int64), np.asarray(stamp, dtype=np.int64)


def _message_at(reader: Any, ts: Any, conn: Any, t_ns: int, stamp_ns: int) -> Any:
    for _, _, raw in reader.messages([conn], start=t_ns, stop=t_ns + 1):
        msg = ts.deserialize_cdr(raw, conn.msgtype)
        if _stamp_ns(msg) == stamp_ns:
            return msg
    raise RecordingError(f"message of {conn.topic!r} at {t_ns} ns vanished", field="recording")


def read_recording(
    path: str | Path,
    *,
    time_s: float | None = None,
    topics: RecordingTopics = RecordingTopics(),
    max_skew_s: float = MAX_SKEW_S,
) -> RecordedFrame:
    """The colour frame and its aligned depth nearest a time of a ROS 2 recording.

    A pair is a colour frame and the depth frame whose header stamp is nearest its own,
    complete when they differ by at most ``max_skew_s``. The camera info is the one
    stamped nearest the colour frame.

    Args:
        path: A ``.db3`` file (its folder's ``metadata.yaml`` is not needed) or a rosbag2
            folder.
        time_s: Seconds from the recording's start; the complete pair recorded nearest it.
            None: the first complete pair.
        topics: Which topics to read (:class:`RecordingTopics`).
        max_skew_s: Largest colour–depth stamp difference of a pair [s].

    Raises:
        RecordingError: Not a readable recording, no colour, depth or camera_info topic
            (or several of a kind), no complete pair, an unsupported encoding, colour,
            depth and camera_info of different sizes, or no intrinsics in the camera info.
    """
    with _open(Path(path)) as reader:
        ts = _typestore(list(reader.connections))
        color, depth, info = _pick_topics(reader, ts, topics)
        c_rec, c_stamp = _stamps(reader, ts, color)
        d_rec, d_stamp = _stamps(reader, ts, depth)
        if len(c_stamp) == 0 or len(d_stamp) == 0:
            empty = color.topic if len(c_stamp) == 0 else depth.topic
            raise RecordingError(f"topic {empty!r} holds no message", field="recording")
        order = np.argsort(d_stamp, kind="stable")
        ds = d_stamp[order]
        j = np.clip(np.searchsorted(ds, c_stamp), 1, max(len(ds) - 1, 1))
        lo = np.clip(j - 1, 0, len(ds) - 1)
        hi = np.clip(j, 0, len(ds) - 1)
        nearer_hi = np.abs(ds[hi] - c_stamp) < np.abs(ds[lo] - c_stamp)
        pick = np.where(nearer_hi, hi, lo)
        skew = np.abs(ds[pick] - c_stamp)
        complete = np.flatnonzero(skew <= max_skew_s * 1e9)
        if len(complete) == 0:
            raise RecordingError(
                f"no colour frame has a depth frame within {max_skew_s * 1e3:g} ms (nearest: "
                f"{skew.min() / 1e6:.3g} ms)",
                field="recording",
            )
        start = int(min(c_rec.min(), d_rec.min()))
        if time_s is None:
            i = int(complete[np.argmin(c_rec[complete])])
        else:
            duration = (max(c_rec.max(), d_rec.max()) - start) / 1e9
            if not (0.0 <= time_s <= duration):
                raise RecordingError(
                    f"time {time_s} s lies outside the recording's 0 to {duration:.3f} s",
                    field="time_s",
                )
            i = int(complete[np.argmin(np.abs(c_rec[complete] - start - time_s * 1e9))])
        k = int(order[pick[i]])
        c_msg = _message_at(reader, ts, color, int(c_rec[i]), int(c_stamp[i]))
        d_msg = _message_at(reader, ts, depth, int(d_rec[k]), int(d_stamp[k]))
        info_msg, best = None, None
        for _, _, raw in reader.messages([info]):
            m = ts.deserialize_cdr(raw, INFO_TYPE)
            gap = abs(_stamp_ns(m) - int(c_stamp[i]))
            if best is None or gap < best:
                info_msg, best = m, gap
        if info_msg is None:
            raise RecordingError(
                f"camera_info topic {info.topic!r} holds no message: no intrinsics",
                field="camera_info",
            )
    rgb = decode_color(c_msg)
    depth_m = decode_depth(d_msg)
    intr, model, coeffs = intrinsics_from_info(info_msg)
    if depth_m.shape != rgb.shape[:2]:
        raise RecordingError(
            f"colour is {rgb.shape[1]} x {rgb.shape[0]} px but depth {depth_m.shape[1]} x "
            f"{depth_m.shape[0]} px: {depth.topic!r} is not aligned to colour (record "
            "aligned_depth_to_color with the wrapper's align_depth.enable:=true)",
            field="depth",
        )
    if (intr.height, intr.width) != rgb.shape[:2]:
        raise RecordingError(
            f"camera_info is for {intr.width} x {intr.height} px, the colour image is "
            f"{rgb.shape[1]} x {rgb.shape[0]} px: {info.topic!r} is not the colour camera's",
            field="camera_info",
        )
    return RecordedFrame(
        rgb=rgb,
        depth_m=depth_m,
        intrinsics=intr,
        distortion_model=model,
        distortion_coeffs=coeffs,
        stamp_s=int(c_stamp[i]) / 1e9,
        time_s=(int(c_rec[i]) - start) / 1e9,
        topics=(color.topic, depth.topic, info.topic),
    )
