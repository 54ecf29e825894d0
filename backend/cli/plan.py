"""``hullscan plan``: plan a raster scan of an ROI of a capture directory."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def register(app: typer.Typer) -> None:
    """Add the ``plan`` command to the root app."""

    @app.command("plan")
    def plan(
        capture: Annotated[Path, typer.Option("--capture", help="Capture directory.")],
        roi: Annotated[
            Path, typer.Option("--roi", help='roi.json: {"polygons": [[[u, v], ...]]}.')
        ],
        out: Annotated[Path, typer.Option("--out", help="Where to write plan.json.")],
        strategy: Annotated[str, typer.Option(help="closest | longest | shortest")] = "longest",
        direction: Annotated[str, typer.Option(help="rows | cols")] = "rows",
        spacing: Annotated[float, typer.Option("--spacing", help="Line spacing [m].")] = 0.020,
        step: Annotated[float, typer.Option("--step", help="Waypoint step [m].")] = 0.010,
        locate: Annotated[str, typer.Option(help="large | none")] = "large",
        margin: Annotated[float, typer.Option("--margin", help="Safety margin [m].")] = 0.01,
    ) -> None:
        """Plan a collision-checked raster scan (plan.json, docs/plan-format.md)."""
        from rich.console import Console
        from rich.progress import Progress

        from backend.core.errors import HullscanError
        from backend.perception.capture import load_capture
        from backend.perception.roi import load_roi
        from backend.planning.plan import make_plan

        console = Console(stderr=True)
        try:
            cap = load_capture(capture)
            region = load_roi(roi)
            with Progress(console=console, transient=True) as bar:
                task = bar.add_task("planning", total=1.0)

                def progress(fraction: float, stage: str) -> None:
                    bar.update(task, completed=fraction, description=stage)

                p = make_plan(
                    cap,
                    region,
                    strategy=strategy,  # type: ignore[arg-type]
                    direction=direction,  # type: ignore[arg-type]
                    spacing_m=spacing,
                    step_m=step,
                    locate=locate,  # type: ignore[arg-type]
                    margin_m=margin,
                    progress=progress,
                )
            p.write(out)
        except HullscanError as exc:
            console.print(f"[red]error:[/red] {exc.message}")
            raise typer.Exit(code=2) from exc
        m = p.meta
        console.print(
            f"wrote {out}: {m['n_waypoints']} waypoints on {m['n_lines']} lines, "
            f"{m['n_rejected']} rejected, strategy {p.cspace.strategy}, "
            f"{p.timings_ms['total']:.0f} ms"
        )
