"""``hullscan tap``: execute a tap-tester plan in the simulated (MuJoCo) cell, write the tap maps."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer


def register(app: typer.Typer) -> None:
    """Add the ``tap`` command to the root app."""
    app.command("tap")(tap)


def tap(
    scene: Annotated[str, typer.Option("--scene", help="Built-in scene name or scene file.")],
    plan: Annotated[Path, typer.Option("--plan", help="plan.json made with --tool tap_tester.")],
    out: Annotated[Path, typer.Option("--out", help="Tap output directory.")],
    station: Annotated[int, typer.Option("--station", help="Station index.")] = 0,
    seed: Annotated[int, typer.Option("--seed", help="Noise seed.")] = 0,
) -> None:
    """Tap every waypoint of PLAN on SCENE's station; write taps.npz, indications.json, maps.

    Exit status: 0 every waypoint tapped; 1 a protective stop (the taps made so far are
    written); 2 bad input (a plan for another tool, a grid finer than the tapper
    footprint, another scene or station: nothing written).
    """
    from rich.progress import BarColumn, Progress, TextColumn

    from backend.control import ControlError, load_plan
    from backend.core.errors import HullscanError
    from sim.scene import load_scene
    from sim.tap_run import run_tap_scan

    try:
        load_plan(plan)  # readable and well-formed
        doc = json.loads(plan.read_text())
        sc = load_scene(scene)
        from backend.control import tap_plan_from_dict

        tap_plan_from_dict(doc)
    except (ControlError, HullscanError) as exc:
        typer.echo(f"error: {exc.message}; nothing written", err=True)
        raise typer.Exit(code=2) from exc
    with Progress(
        TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}")
    ) as bar:
        task = bar.add_task("approach", total=len(doc.get("waypoints", [])))

        def on_progress(i: int, n: int, stage: str) -> None:
            bar.update(task, completed=i, description=stage)

        try:
            run = run_tap_scan(sc, station, doc, out, seed=seed, on_progress=on_progress)
        except (ControlError, HullscanError) as exc:
            typer.echo(f"error: {exc.message}; nothing written", err=True)
            raise typer.Exit(code=2) from exc
        bar.update(task, completed=int(run.result.reached.sum()), description="done")
    typer.echo(json.dumps(run.summary, indent=2))
    if run.maps is not None:
        for ind in run.maps.indications:
            typer.echo(
                f"indication ({ind.metric}): centre {[round(float(x), 3) for x in ind.p]} m, "
                f"{ind.size_m[0] * 1e3:.0f} × {ind.size_m[1] * 1e3:.0f} mm, "
                f"{ind.area_m2 * 1e4:.0f} cm²"
            )
    typer.echo(str(out))
    if not run.result.completed:
        raise typer.Exit(code=1)
