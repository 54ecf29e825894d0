"""`hullscan scan`: execute a plan as a contact scan in the simulated (MuJoCo) cell, write the scan dir."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer


def register(app: typer.Typer) -> None:
    """Add the ``scan`` command to the root app."""
    app.command("scan")(scan)


def scan(
    scene: Annotated[str, typer.Option("--scene", help="Built-in scene name or scene file.")],
    plan: Annotated[Path, typer.Option("--plan", help="plan.json (docs/scan-format.md).")],
    out: Annotated[Path, typer.Option("--out", help="Scan output directory.")],
    station: Annotated[int, typer.Option("--station", help="Station index.")] = 0,
    speed: Annotated[float, typer.Option("--speed", help="TCP speed [m/s].")] = 0.03,
    seed: Annotated[int, typer.Option("--seed", help="Noise seed.")] = 0,
) -> None:
    """Run PLAN on SCENE's station and write telemetry, C-scans, friction maps, twin, summary."""
    from rich.progress import BarColumn, Progress, TextColumn

    from backend.control import (
        ContactScanner,
        ControlError,
        ScanConfig,
        load_plan,
        start_configuration,
    )
    from backend.core.errors import HullscanError
    from backend.reconstruction import write_scan_dir
    from sim.cell import build_cell
    from sim.scene import load_scene

    if not 0.0 < speed <= 0.1:
        typer.echo("error: --speed must be in (0, 0.1] m/s", err=True)
        raise typer.Exit(code=2)
    try:
        p = load_plan(plan)
        sc = load_scene(scene)
        # the robot stands where the capture was taken; the scan starts with the approach
        q0 = start_configuration(p, scene=sc.name, station=station)
    except (ControlError, HullscanError) as exc:
        typer.echo(f"error: {exc.message}", err=True)
        raise typer.Exit(code=2) from exc
    cell = build_cell(sc, station, q0=q0, seed=seed)
    with Progress(
        TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}")
    ) as bar:
        task = bar.add_task("approach", total=len(p))

        def on_progress(i: int, n: int, stage: str) -> None:
            bar.update(task, completed=i, description=stage)

        scanner = ContactScanner(
            cell.robot,
            cell.lasers,
            cell.probe,
            config=ScanConfig(speed_m_s=speed),
            on_progress=on_progress,
        )
        result = scanner.run(p)
        bar.update(task, completed=int(result.reached.sum()), description="processing")
        res = write_scan_dir(
            result,
            out,
            material=cell.world.part.material.name,
            extra_summary={"scene": scene, "station": station},
        )
    keys = (
        "completed",
        "coverage_fraction",
        "force_mean_n",
        "force_std_n",
        "normal_error_deg_p95",
        "probe_offset_std_mm",
        "sim_time_s",
        "wall_time_s",
        "real_time_factor",
        "stops",
    )
    typer.echo(json.dumps({k: res.summary.get(k) for k in keys}, indent=2))
    typer.echo(str(out))
    if not result.completed:
        raise typer.Exit(code=1)
