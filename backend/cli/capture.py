"""`hullscan capture import`: one frame of a ROS 2 RealSense recording as a capture folder."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def register(app: typer.Typer) -> None:
    """Add the ``capture`` command group (``capture import``) to the root app."""
    group = typer.Typer(no_args_is_help=True, pretty_exceptions_enable=False, rich_markup_mode=None)
    group.command("import")(import_cmd)
    app.add_typer(group, name="capture", help="Captures from real cameras: import a recording.")


def import_cmd(
    recording: Annotated[
        Path, typer.Argument(help="The ROS 2 recording: a .db3 file or a rosbag2 folder.")
    ],
    robot_pose: Annotated[
        Path,
        typer.Option(
            "--robot-pose",
            help="JSON: 6 joint angles [rad], a 4 x 4 T_base_camera, or an object with "
            "joint_positions (and joint_path_to_capture) or T_base_camera.",
        ),
    ],
    out: Annotated[Path, typer.Option("--out", help="The capture folder to create.")],
    tool: Annotated[
        str, typer.Option("--tool", help="Tool calibration (name or YAML) of the camera mount.")
    ] = "cw_probe",
    time_s: Annotated[
        float | None,
        typer.Option(
            "--time-s",
            help="Seconds from the recording's start [s]; default: the first colour + depth pair.",
        ),
    ] = None,
    color_topic: Annotated[
        str | None,
        typer.Option("--color-topic", help="Default /camera/camera/color/image_raw."),
    ] = None,
    depth_topic: Annotated[
        str | None,
        typer.Option(
            "--depth-topic", help="Default /camera/camera/aligned_depth_to_color/image_raw."
        ),
    ] = None,
    info_topic: Annotated[
        str | None,
        typer.Option("--info-topic", help="Default /camera/camera/color/camera_info."),
    ] = None,
) -> None:
    """Write the capture folder OUT from one aligned frame of RECORDING at the robot pose."""
    from backend.core.errors import HullscanError
    from backend.formats import RecordingTopics, import_recording, parse_robot_pose

    try:
        pose = parse_robot_pose(robot_pose.read_bytes())
        written = import_recording(
            recording,
            pose,
            out,
            tool=tool,
            time_s=time_s,
            topics=RecordingTopics(color=color_topic, depth=depth_topic, info=info_topic),
        )
    except OSError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    except HullscanError as exc:
        typer.echo(f"error: {exc.message}", err=True)
        raise typer.Exit(2) from None
    typer.echo(f"wrote capture {written}")
