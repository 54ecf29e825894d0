"""`hullscan robot` commands."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Annotated

import typer

app = typer.Typer(no_args_is_help=True, rich_markup_mode=None)


@app.command("export")
def export(
    out: Annotated[Path, typer.Option("--out", help="Directory to write the files into.")],
    tool: Annotated[
        str, typer.Option("--tool", help="Tool: cw_probe, tap_tester or a calibration YAML path.")
    ] = "cw_probe",
) -> None:
    """Write ur10e.urdf, ur10e.xml (MJCF) and the tool calibration YAML into OUT.

    Prints the files written, then the joint ranges both models carry.
    """
    from backend.robot import (
        JOINT_RANGES_SOURCE,
        UR10E,
        RobotError,
        load_tool_calibration,
        mjcf_string,
        urdf_string,
    )

    try:
        cal = load_tool_calibration(tool)
    except RobotError as exc:
        typer.echo(f"error: {exc.message}", err=True)
        raise typer.Exit(code=2) from exc
    out.mkdir(parents=True, exist_ok=True)
    files = {
        out / "ur10e.urdf": urdf_string(cal),
        out / "ur10e.xml": mjcf_string(cal),
    }
    for path, text in files.items():
        path.write_text(text)
    yaml_out = out / f"{cal.name}.yaml"
    if cal.source.resolve() != yaml_out.resolve():
        shutil.copyfile(cal.source, yaml_out)
    for path in (*files, yaml_out):
        typer.echo(str(path))
    typer.echo(f"joint ranges ({JOINT_RANGES_SOURCE}):")
    for line in UR10E.joint_ranges_text():
        typer.echo(f"  {line}")
