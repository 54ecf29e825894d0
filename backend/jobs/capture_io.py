"""Captures between the capture format, the artifact store and the captures table.

Used by the upload route and by jobs that create (``sim.capture``) or read
(``plan``) captures, so both paths validate and persist exactly the same way.

A capture's rows are written (and checked by the database) before its files are stored, so
a capture refused for any reason leaves no file in the store without a row. QR payloads read
from the image are made storable text first (no NUL, no unpaired surrogate).
"""

from __future__ import annotations

import hashlib
import json
import logging
from collections.abc import Mapping
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from backend.db import Capture as CaptureRow
from backend.db import crud
from backend.perception import Capture, CaptureError, decode_markers, parse_capture
from backend.storage import ArtifactInfo, ArtifactStore

log = logging.getLogger(__name__)

CAPTURE_MEDIA_TYPES = {
    "rgb.png": "image/png",
    "depth.png": "image/png",
    "camera.json": "application/json",
}
"""The files of the capture format (docs/capture-format.md) and their media types."""
SCENE_LENGTH = int(getattr(CaptureRow.__table__.c.scene.type, "length", None) or 128)
"""Longest ``camera.json`` ``scene`` a capture row holds [characters]."""


def parse_capture_files(files: Mapping[str, bytes]) -> Capture:
    """The validated capture of the files ``rgb.png``, ``depth.png`` and ``camera.json``.

    Raises:
        CaptureError: A file is malformed (names the file or key).
    """
    try:
        capture = parse_capture(
            rgb_png=files["rgb.png"],
            depth_png=files["depth.png"],
            camera_json=files["camera.json"],
        )
    except (UnicodeDecodeError, RecursionError) as exc:
        # The JSON reader raises these for bytes that are not UTF-8 (or -16/-32) text and for
        # nesting past its stack, where parse_camera_json only expects JSONDecodeError.
        what = "nested too deeply" if isinstance(exc, RecursionError) else "not UTF-8 text"
        raise CaptureError(f"camera.json is not valid JSON: {what}", field="camera.json") from exc
    scene = capture.meta.get("scene")
    if isinstance(scene, str) and (len(scene) > SCENE_LENGTH or storable_payload(scene) != scene):
        raise CaptureError(
            f"camera.json.scene must be at most {SCENE_LENGTH} characters of text without NUL",
            field="camera.json.scene",
        )
    return capture


def storable_payload(payload: str) -> str:
    """``payload`` as text both databases store and compare: NUL and unpaired surrogates
    (what a QR code's byte segment can decode to) become U+FFFD. Registered payloads hold
    neither, so such a payload never matches a part."""
    if payload.isascii() and "\x00" not in payload:
        return payload
    return "".join("\ufffd" if ch == "\x00" or "\ud800" <= ch <= "\udfff" else ch for ch in payload)


def read_markers(capture: Capture) -> list[dict[str, Any]]:
    """The QR codes in the capture's colour image, as stored with its row.

    A code whose bytes a decoder cannot turn into text (OpenCV raises on invalid UTF-8)
    must not fail the capture: the image is then stored without its codes, and a warning
    logged.
    """
    try:
        found = decode_markers(capture.rgb)
    except UnicodeDecodeError as exc:
        log.warning("a QR code in the image is not UTF-8 text; no codes kept (%s)", exc)
        return []
    markers: dict[str, dict[str, Any]] = {}
    for m in found:
        payload = storable_payload(m.payload)
        markers.setdefault(
            payload,
            {
                "payload": payload,
                "corners_px": np.round(m.corners_px, 3).tolist(),
                "decoder": m.decoder,
                "refined": m.refined,
            },
        )
    return list(markers.values())


def save_capture_files(
    session: Session,
    store: ArtifactStore,
    files: Mapping[str, bytes],
    *,
    source: str,
    part_id: str | None = None,
    session_id: str | None = None,
    station_id: str | None = None,
) -> CaptureRow:
    """Validate a capture's three files, store them and insert the capture row.

    Args:
        session: Database session (the caller commits).
        store: Where the files' bytes go.
        files: The bytes of each file of :data:`CAPTURE_MEDIA_TYPES`, by file name.
        source: How the capture was taken (``"upload"``, ``"simulator"``).
        part_id: The part it shows, if known.
        session_id: The inspection session it belongs to, if any.
        station_id: The station it was taken from, if any.

    Everything is validated before anything is written; the row and its artifact rows are
    flushed in the caller's transaction (so a later failure rolls them back together), and
    only then are the files stored: a capture the database refuses (an unknown part,
    session or station, a station of another session) stores no file.
    The QR codes in the colour image are read and kept with the row; when no part,
    session or station is given and the codes belong to exactly one registered part, the
    capture is attached to that part (:func:`attach_by_markers`).

    Raises:
        CaptureError: A file is malformed (names the file or key).
        RecordNotFoundError: ``part_id``/``session_id``/``station_id`` does not exist.
        RecordConflictError: The ids contradict each other (a station of another session).
    """
    capture = parse_capture_files(files)
    markers = read_markers(capture)
    if part_id is None and session_id is None and station_id is None:
        part_id = attach_by_markers(session, [m["payload"] for m in markers])
    infos = {
        name: ArtifactInfo(hashlib.sha256(files[name]).hexdigest(), len(files[name]))
        for name in CAPTURE_MEDIA_TYPES
    }
    for name, media in CAPTURE_MEDIA_TYPES.items():
        crud.register_artifact(session, info=infos[name], media_type=media, original_name=name)
    digests = {name: info.digest for name, info in infos.items()}
    K = capture.intrinsics.K
    meta: dict[str, Any] = capture.meta
    row = crud.create_capture(
        session,
        rgb_digest=digests["rgb.png"],
        depth_digest=digests["depth.png"],
        depth_scale_m=capture.depth_scale,
        intrinsics={
            "width": capture.intrinsics.width,
            "height": capture.intrinsics.height,
            "fx": float(K[0, 0]),
            "fy": float(K[1, 1]),
            "cx": float(K[0, 2]),
            "cy": float(K[1, 2]),
            "camera_json_digest": digests["camera.json"],
        },
        source=source,
        part_id=part_id,
        session_id=session_id,
        station_id=station_id,
        T_base_camera=capture.T_base_camera,
        T_base_flange=capture.T_base_flange,
        joint_positions=None if capture.joint_positions is None else capture.joint_positions,
        scene=meta.get("scene") if isinstance(meta.get("scene"), str) else None,
        markers=markers,
    )
    for name, info in infos.items():
        stored = store.put_bytes(files[name])
        if stored != info:  # the store names bytes by the same sha256
            raise RuntimeError(f"{name}: the store returned {stored}, expected {info}")
    return row


def attach_by_markers(session: Session, payloads: list[str]) -> str | None:
    """The part a capture showing these QR payloads belongs to: the one registered part
    that carries any of them, or None (no registered code, or codes of several parts)."""
    parts = set(crud.part_ids_by_payload(session, payloads=payloads).values())
    return parts.pop() if len(parts) == 1 else None


def capture_files(session: Session, store: ArtifactStore, *, capture_id: str) -> dict[str, bytes]:
    """The capture's files in the capture format (``rgb.png``, ``depth.png``, ``camera.json``)."""
    row = crud.get_capture(session, capture_id=capture_id)
    files = {"rgb.png": store.read_bytes(row.rgb_digest)}
    if row.depth_digest is not None:
        files["depth.png"] = store.read_bytes(row.depth_digest)
    cam_digest = row.intrinsics.get("camera_json_digest")
    if isinstance(cam_digest, str):
        files["camera.json"] = store.read_bytes(cam_digest)
    else:
        intr = row.intrinsics
        K = [[intr["fx"], 0.0, intr["cx"]], [0.0, intr["fy"], intr["cy"]], [0.0, 0.0, 1.0]]
        cam = {
            "width": intr["width"],
            "height": intr["height"],
            "K": K,
            "depth_scale": row.depth_scale_m,
            "T_base_camera": row.T_base_camera or np.eye(4).tolist(),
            "T_base_flange": row.T_base_flange,
            "joint_positions": row.joint_positions,
            "scene": row.scene,
        }
        files["camera.json"] = json.dumps(cam).encode()
    return files


def load_capture(session: Session, store: ArtifactStore, *, capture_id: str) -> Capture:
    """The validated :class:`~backend.perception.capture.Capture` of a stored capture."""
    return parse_capture_files(capture_files(session, store, capture_id=capture_id))
