import io
import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from backend.perception import CaptureError, load_capture, parse_capture


def _png(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="PNG")
    return buf.getvalue()


def make_capture_files(w: int = 64, h: int = 48) -> dict[str, bytes]:
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
    depth = np.full((h, w), 5000, dtype=np.uint16)  # 0.5 m at 100 µm units
    depth[0, 0] = 0
    cam = {
        "width": w,
        "height": h,
        "K": [[50.0, 0, w / 2], [0, 50.0, h / 2], [0, 0, 1]],
        "depth_scale": 1e-4,
        "T_base_camera": np.eye(4).tolist(),
        "T_base_flange": np.eye(4).tolist(),
        "joint_positions": [0.0] * 6,
        "scene": "test",
        "station": 0,
    }
    return {"rgb_png": _png(rgb), "depth_png": _png(depth), "camera_json": json.dumps(cam).encode()}


def test_parse_valid_capture() -> None:
    cap = parse_capture(**make_capture_files())
    assert cap.rgb.shape == (48, 64, 3) and cap.rgb.dtype == np.uint8
    assert cap.depth_m.dtype == np.float32
    assert cap.depth_m[1, 1] == pytest.approx(0.5)
    assert cap.depth_m[0, 0] == 0.0
    assert cap.meta["scene"] == "test"


def test_truncated_png_rejected() -> None:
    files = make_capture_files()
    files["rgb_png"] = files["rgb_png"][: len(files["rgb_png"]) // 2]
    with pytest.raises(CaptureError, match=r"rgb\.png could not be decoded") as e:
        parse_capture(**files)
    assert e.value.field == "rgb.png"


def test_depth_wrong_dtype_rejected() -> None:
    files = make_capture_files()
    files["depth_png"] = _png(np.zeros((48, 64), dtype=np.uint8))
    with pytest.raises(CaptureError, match="single-channel 16-bit"):
        parse_capture(**files)


def test_depth_wrong_size_rejected() -> None:
    files = make_capture_files()
    files["depth_png"] = _png(np.zeros((40, 64), dtype=np.uint16))
    with pytest.raises(CaptureError, match=r"depth\.png is 64x40 px but camera\.json says 64x48"):
        parse_capture(**files)


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("K", [[0.0, 0, 32], [0, 50.0, 24], [0, 0, 1]], "fx, fy must be > 0"),
        ("K", [[50.0, 0, 32], [0, -1.0, 24], [0, 0, 1]], "fx, fy must be > 0"),
        ("depth_scale", 0.0, "greater than 0"),
        ("width", -5, "greater than 0"),
        ("T_base_camera", (2 * np.eye(4)).tolist(), "proper rotation"),
        ("joint_positions", [0.0] * 5, "6 finite joint angles"),
    ],
)
def test_bad_camera_json_names_field(key: str, value: object, message: str) -> None:
    files = make_capture_files()
    cam = json.loads(files["camera_json"])
    cam[key] = value
    files["camera_json"] = json.dumps(cam).encode()
    with pytest.raises(CaptureError, match=message) as e:
        parse_capture(**files)
    assert e.value.field is not None and e.value.field.startswith(f"camera.json.{key}")


def test_not_json_rejected() -> None:
    files = make_capture_files()
    files["camera_json"] = b"{not json"
    with pytest.raises(CaptureError, match="not valid JSON"):
        parse_capture(**files)


def test_load_capture_missing_file(tmp_path: Path) -> None:
    files = make_capture_files()
    (tmp_path / "rgb.png").write_bytes(files["rgb_png"])
    (tmp_path / "camera.json").write_bytes(files["camera_json"])
    with pytest.raises(CaptureError, match=r"has no depth\.png"):
        load_capture(tmp_path)
    (tmp_path / "depth.png").write_bytes(files["depth_png"])
    assert load_capture(tmp_path).intrinsics.width == 64


def _with_camera(**keys: object) -> dict[str, bytes]:
    files = make_capture_files()
    cam = json.loads(files["camera_json"])
    cam.update(keys)
    files["camera_json"] = json.dumps(cam).encode()
    return files


Q_CAP = [0.3, -1.2, 1.4, -0.8, 1.1, 0.4]
HOME = [0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0]


def test_joint_path_to_capture_is_read_as_an_array() -> None:
    path = [HOME, [0.1, -1.4, 0.7, -1.2, 0.6, 0.2], Q_CAP]
    cap = parse_capture(**_with_camera(joint_positions=Q_CAP, joint_path_to_capture=path))
    assert cap.joint_path_to_capture is not None
    assert cap.joint_path_to_capture.shape == (3, 6)
    assert cap.joint_path_to_capture.dtype == np.float64
    np.testing.assert_array_equal(cap.joint_path_to_capture, path)
    assert "joint_path_to_capture" not in cap.meta
    # a single row: the robot was already there; absent: unknown
    one = parse_capture(**_with_camera(joint_positions=Q_CAP, joint_path_to_capture=[Q_CAP]))
    assert one.joint_path_to_capture is not None and one.joint_path_to_capture.shape == (1, 6)
    assert parse_capture(**make_capture_files()).joint_path_to_capture is None


@pytest.mark.parametrize(
    ("path", "message"),
    [
        ([], "one or more rows of 6 joint angles"),
        ([[0.0] * 5, Q_CAP], "one or more rows of 6 joint angles"),
        ([HOME, [float("nan")] * 6, Q_CAP], "finite joint angles"),
        ([[0.0, 0.0, 3.2, 0.0, 0.0, 0.0], Q_CAP], r"row 0: elbow_joint = 3\.2 rad lies outside"),
        ([HOME, [0.0, 0.0, 0.0, 0.0, -6.3, 0.0], Q_CAP], r"row 1: wrist_2_joint = -6\.3 rad"),
        ([HOME, [q + 1e-6 for q in Q_CAP]], "last row .* must equal joint_positions"),
    ],
)
def test_bad_joint_path_to_capture_names_the_problem(path: list, message: str) -> None:  # type: ignore[type-arg]
    files = _with_camera(joint_positions=Q_CAP, joint_path_to_capture=path)
    with pytest.raises(CaptureError, match=message) as e:
        parse_capture(**files)
    assert e.value.field == "camera.json.joint_path_to_capture"


def test_joint_path_to_capture_needs_joint_positions() -> None:
    files = make_capture_files()
    cam = json.loads(files["camera_json"])
    del cam["joint_positions"]
    cam["joint_path_to_capture"] = [HOME]
    files["camera_json"] = json.dumps(cam).encode()
    with pytest.raises(CaptureError, match="needs joint_positions"):
        parse_capture(**files)


def test_joint_path_end_within_tolerance_is_accepted() -> None:
    end = [q + 5e-10 for q in Q_CAP]
    edge = [0.0, 0.0, np.pi, 0.0, 0.0, 2 * np.pi]  # the ranges' edges are inside
    cap = parse_capture(**_with_camera(joint_positions=Q_CAP, joint_path_to_capture=[edge, end]))
    assert cap.joint_path_to_capture is not None


def _png_header_only(width: int, height: int) -> bytes:
    """A PNG whose header claims ``width`` × ``height`` RGB pixels, with no image data."""
    import struct
    import zlib

    def chunk(kind: bytes, body: bytes) -> bytes:
        crc = zlib.crc32(kind + body) & 0xFFFFFFFF
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", crc)

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IEND", b"")


@pytest.mark.parametrize(
    ("side", "message"),
    [
        (7000, r"rgb\.png is 7000x7000 px; at most 40,000,000 pixels"),
        (16000, r"rgb\.png could not be decoded: .*decompression bomb"),  # Pillow's own limit
    ],
)
def test_an_image_too_large_is_refused_from_its_header(side: int, message: str) -> None:
    files = make_capture_files()
    files["rgb_png"] = _png_header_only(side, side)
    with pytest.raises(CaptureError, match=message):
        parse_capture(**files)
