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
) -> None:
    """Take a simulated D415 capture at a station and write it in the capture format."""
    import numpy as np

    from backend.core.errors import HullscanError

    from .capture import capture_station, write_capture

    try:
        cap = capture_station(
            scene,
            station,
            look_at=None if look_at is None else np.asarray(look_at, dtype=np.float64),
            distance=distance,
            seed=seed,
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
