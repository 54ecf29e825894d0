"""Captures from ROS 2 recordings: upload a RealSense ``.db3`` and the robot's pose.

The recording is imported as ``hullscan capture import`` does it
(:func:`backend.formats.import_recording`, docs/recordings.md) into a temporary folder, and
the capture written there is stored exactly like an uploaded capture
(:func:`backend.jobs.save_capture_files`). Nothing is stored unless the whole import and
the capture's validation succeed.
"""

from __future__ import annotations

import re
import sqlite3
import struct
import tempfile
from pathlib import Path
from typing import Annotated, BinaryIO, Literal

from fastapi import APIRouter, File, Form, UploadFile
from pydantic import StringConstraints

from backend.api.auth import OperatorDep, recorded_name
from backend.api.deps import ServicesDep, SessionDep
from backend.api.schemas import IdStr
from backend.api.schemas.captures import CapturePublic
from backend.api.schemas.problems import problem_responses
from backend.formats import RecordingError, RecordingTopics, import_recording, parse_robot_pose
from backend.jobs import save_capture_files
from backend.storage import ArtifactTooLargeError

from .captures import CHUNK

router = APIRouter(prefix="/captures", tags=["captures"])

ROBOT_POSE_MAX_CHARS = 256 * 1024
"""Longest ``robot_pose`` JSON [characters]: a joint path of some thousand configurations."""
TOPIC_MAX_CHARS = 256
"""Longest topic name accepted [characters]."""
CAPTURE_FILES = ("rgb.png", "depth.png", "camera.json")
_SAFE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,127}")
"""A recording's file name kept in ``camera.json`` (``source``); anything else is renamed."""
_UNDECODABLE = (sqlite3.Error, struct.error, ValueError, IndexError, KeyError, OverflowError)
"""What reading a damaged recording raises below :class:`RecordingError` (rosbags' own
errors are added where it is imported)."""

ToolName = Literal["cw_probe", "tap_tester"]
"""The built-in tool calibrations: a client names one, never a file on the server."""
TopicStr = Annotated[
    str, StringConstraints(min_length=1, max_length=TOPIC_MAX_CHARS, pattern=r"^/[^\x00]*$")
]


def _copy_limited(upload: BinaryIO, dest: Path, limit: int) -> None:
    """Write the upload to ``dest``, refusing more than ``limit`` bytes as it streams."""
    size = 0
    with dest.open("wb") as out:
        while chunk := upload.read(CHUNK):
            size += len(chunk)
            if size > limit:
                raise ArtifactTooLargeError(
                    f"recording is larger than the upload limit of {limit} bytes",
                    max_bytes=limit,
                )
            out.write(chunk)


def _recording_name(filename: str | None) -> str:
    """The name the recording is read under (and kept as in ``camera.json``).

    Raises:
        RecordingError: The upload is not named as a ``.db3`` file.
    """
    name = Path(filename or "").name
    if not name.lower().endswith(".db3"):
        raise RecordingError(
            f"{name!r} is not a ROS 2 recording: upload its .db3 file (SQLite3 storage; "
            "convert a .bag first, docs/recordings.md)",
            field="recording",
        )
    return name if _SAFE_NAME.fullmatch(name) else "recording.db3"


def _import_files(
    recording: UploadFile,
    robot_pose: str,
    *,
    limit: int,
    tool: str,
    time_s: float | None,
    topics: RecordingTopics,
) -> dict[str, bytes]:
    """The capture files (``rgb.png``, ``depth.png``, ``camera.json``) of one recorded frame.

    Raises:
        RecordingError: The pose, the recording or its frame is not usable (the message
            names which, with the uploaded file's name, never the server's paths).
        ArtifactTooLargeError: The recording is over ``limit`` bytes.
    """
    from rosbags.serde import SerdeError
    from rosbags.typesys import TypesysError

    pose = parse_robot_pose(robot_pose)
    name = _recording_name(recording.filename)
    with tempfile.TemporaryDirectory(prefix="hullscan-recording-") as tmp:
        bag = Path(tmp) / name
        _copy_limited(recording.file, bag, limit)
        try:
            out = import_recording(
                bag, pose, Path(tmp) / "capture", tool=tool, time_s=time_s, topics=topics
            )
        except RecordingError as exc:
            raise RecordingError(exc.message.replace(str(bag), name), field=exc.field) from None
        except (*_UNDECODABLE, SerdeError, TypesysError) as exc:
            raise RecordingError(
                f"{name!r} cannot be decoded as a ROS 2 recording ({type(exc).__name__}: "
                f"{str(exc).replace(str(bag), name)[:200]})",
                field="recording",
            ) from None
        return {f: (out / f).read_bytes() for f in CAPTURE_FILES}


@router.post("/import", status_code=201, responses=problem_responses(409))
def import_recorded_capture(
    services: ServicesDep,
    session: SessionDep,
    who: OperatorDep,
    recording: Annotated[
        UploadFile,
        File(description="The ROS 2 recording's .db3 file (colour, aligned depth, camera_info)."),
    ],
    robot_pose: Annotated[
        str,
        Form(
            max_length=ROBOT_POSE_MAX_CHARS,
            description="JSON: 6 UR10e joint angles [rad], a 4 x 4 T_base_camera [m], or an "
            "object with joint_positions (and joint_path_to_capture) or T_base_camera.",
        ),
    ],
    tool: Annotated[
        ToolName, Form(description="Tool calibration whose camera mount places the camera.")
    ] = "cw_probe",
    time_s: Annotated[
        float | None,
        Form(
            ge=0.0,
            allow_inf_nan=False,
            description="Seconds from the recording's start [s]; default: the first colour + "
            "depth pair.",
        ),
    ] = None,
    color_topic: Annotated[
        TopicStr | None, Form(description="Default /camera/camera/color/image_raw.")
    ] = None,
    depth_topic: Annotated[
        TopicStr | None,
        Form(description="Default /camera/camera/aligned_depth_to_color/image_raw."),
    ] = None,
    info_topic: Annotated[
        TopicStr | None, Form(description="Default /camera/camera/color/camera_info.")
    ] = None,
    part_id: Annotated[IdStr | None, Form()] = None,
    session_id: Annotated[IdStr | None, Form()] = None,
    station_id: Annotated[IdStr | None, Form()] = None,
) -> CapturePublic:
    """Import one frame of a RealSense ROS 2 recording as a capture (multipart).

    The frame, its intrinsics and the camera pose are what ``hullscan capture import``
    writes from the same recording and pose (docs/recordings.md). A bad pose, a file that
    is not a recording, a recording without depth, camera_info or a complete colour +
    depth pair, or a capture that does not validate give a 422 naming the field; an
    unknown part, session or station is a 404, a station of another session a 409; a
    recording over ``max_upload_bytes`` a 413. None of them stores a file or a row.
    """
    files = _import_files(
        recording,
        robot_pose,
        limit=services.settings.max_upload_bytes,
        tool=tool,
        time_s=time_s,
        topics=RecordingTopics(color=color_topic, depth=depth_topic, info=info_topic),
    )
    row = save_capture_files(
        session,
        services.store,
        files,
        source="upload",
        part_id=part_id,
        session_id=session_id,
        station_id=station_id,
    )
    row.created_by = recorded_name(who)
    session.commit()
    return CapturePublic.model_validate(row)
