"""`hullscan sim` commands: list the built-in scenes and take simulated captures."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

app = typer.Typer(no_args_is_help=True, rich_markup_mode=None)


@app.command("scenes")
def scenes() -> None:
    """Print the built-in scene names, one per line."""
    from .scene import list_builtin_scenes

    for name in list_builtin_scenes():
        typer.echo(name)


@app.command("capture")
def capture(
    scene: Annotated[str, typer.Option("--scene", help="Built-in scene name or a YAML file.")],
    out: Annotated[Path, typer.Option("--out", help="Output folder.")],
    station: Annotated[str, typer.Option("--station", help="Station index or name.")] = "0",
    look_at: Annotated[
        tuple[float, float, float] | None,
        typer.Option("--look-at", help="Target X Y Z in the station's base frame [m]."),
    ] = None,
    distance: Annotated[
        float | None, typer.Option("--distance", help="Camera stand-off from the target [m].")
    ] = None,
    seed: Annotated[int, typer.Option("--seed", help="Noise seed.")] = 0,
    marker: Annotated[
        str | None,
        typer.Option(
            "--marker",
            help="Image this code (payload) face-on instead (for stitching; --distance "
            "defaults to 0.5 m, --look-at is not allowed).",
        ),
    ] = None,
    match_stations: Annotated[
        str,
        typer.Option(
            "--match-stations",
            help="With --marker: the other stations that image this code, comma-separated; "
            "the shot takes a view all of them reach, so the camera faces the code the same "
            "way from each (a mount calibration error then cancels from their links).",
        ),
    ] = "",
    errors: Annotated[
        str,
        typer.Option(
            "--errors",
            help="Calibration errors of the simulated camera: exact, or realistic (0.5 % "
            "depth-scale bias per capture, the camera mount 1 mm and 0.2° off its nominal "
            "calibration; camera.json holds the nominal pose, truth/camera.json the true one).",
        ),
    ] = "exact",
) -> None:
    """Take a simulated D415 capture at a station and write it in the capture format."""
    import numpy as np

    from backend.core.errors import HullscanError

    from .capture import CAPTURE_ERRORS, capture_marker, capture_station, write_capture

    if errors not in CAPTURE_ERRORS:
        typer.echo(f"error: --errors must be one of {', '.join(CAPTURE_ERRORS)}", err=True)
        raise typer.Exit(2)
    if marker is not None and look_at is not None:
        typer.echo("error: --marker and --look-at exclude each other", err=True)
        raise typer.Exit(2)
    matched = [s.strip() for s in match_stations.split(",") if s.strip()]
    if matched and marker is None:
        typer.echo("error: --match-stations needs --marker", err=True)
        raise typer.Exit(2)
    try:
        if marker is not None:
            cap = capture_marker(
                scene,
                station,
                marker,
                distance=0.5 if distance is None else distance,
                seed=seed,
                errors=CAPTURE_ERRORS[errors],
                match_stations=matched,
            )
        else:
            cap = capture_station(
                scene,
                station,
                look_at=None if look_at is None else np.asarray(look_at, dtype=np.float64),
                distance=distance,
                seed=seed,
                errors=CAPTURE_ERRORS[errors],
            )
    except HullscanError as exc:
        typer.echo(f"error: {exc.message}", err=True)
        raise typer.Exit(2) from None
    path = write_capture(cap, out)
    valid = float((cap.depth_m > 0).mean())
    typer.echo(
        f"wrote {path} (scene {cap.scene}, station {cap.station}, "
        f"{cap.width}x{cap.height}, {valid:.0%} valid depth, {len(cap.markers_base)} markers)"
    )
