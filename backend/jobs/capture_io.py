"""Captures between the capture format, the artifact store and the captures table.

Used by the upload route and by jobs that create (``sim.capture``) or read
(``plan``) captures, so both paths validate and persist exactly the same way.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from backend.db import Capture as CaptureRow
from backend.db import crud
from backend.perception import Capture, decode_markers, parse_capture
from backend.storage import ArtifactStore

CAPTURE_MEDIA_TYPES = {
    "rgb.png": "image/png",
    "depth.png": "image/png",
    "camera.json": "application/json",
}
"""The files of the capture format (docs/capture-format.md) and their media types."""


def parse_capture_files(files: Mapping[str, bytes]) -> Capture:
    """The validated capture of the files ``rgb.png``, ``depth.png`` and ``camera.json``.

    Raises:
        CaptureError: A file is malformed (names the file or key).
    """
    return parse_capture(
        rgb_png=files["rgb.png"], depth_png=files["depth.png"], camera_json=files["camera.json"]
    )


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
    flushed in the caller's transaction (so a later failure rolls them back together).
    The QR codes in the colour image are read and kept with the row; when no part,
    session or station is given and the codes belong to exactly one registered part, the
    capture is attached to that part (:func:`attach_by_markers`).

    Raises:
        CaptureError: A file is malformed (names the file or key).
        RecordNotFoundError: ``part_id``/``session_id``/``station_id`` does not exist.
    """
    capture = parse_capture_files(files)
    markers = [
        {
            "payload": m.payload,
            "corners_px": np.round(m.corners_px, 3).tolist(),
            "decoder": m.decoder,
            "refined": m.refined,
        }
        for m in decode_markers(capture.rgb)
    ]
    if part_id is None and session_id is None and station_id is None:
        part_id = attach_by_markers(session, [m["payload"] for m in markers])
    digests = {}
    for name, media in CAPTURE_MEDIA_TYPES.items():
        info = store.put_bytes(files[name])
        crud.register_artifact(session, info=info, media_type=media, original_name=name)
        digests[name] = info.digest
    K = capture.intrinsics.K
    meta: dict[str, Any] = capture.meta
    return crud.create_capture(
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
