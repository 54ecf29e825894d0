"""``hullscan plan``: plan a raster scan of an ROI of a capture directory."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer


def _duration(s: float) -> str:
    m, sec = divmod(round(s), 60)
    return f"{m} min {sec:02d} s" if m else f"{sec} s"


def _summary(p: Any, out: Path) -> list[str]:
    """Human-readable lines about a plan."""
    m = p.meta
    est = m["estimated_duration_s"]
    speed = m["execution_model"]["speed_m_s"]
    lines = [
        f"wrote {out}: {m['n_waypoints']} of {m['n_raster_waypoints']} waypoints on "
        f"{m['n_lines']} lines, {m['n_chains']} chain(s), {m['n_transfers']} transfer(s) "
        f"({m['n_reconfigurations']} reconfiguration(s))",
        f"planned {100 * m['planned_fraction']:.1f} % of the region (surface within half the "
        "probe aperture of the contact path)",
    ]
    if m["n_rejected"]:
        parts = ", ".join(f"{k} {v}" for k, v in sorted(m["rejection_breakdown"].items()))
        lines.append(f"rejected {m['n_rejected']} waypoint(s): {parts}")
    else:
        lines.append("rejected 0 waypoints")
    if p.approach is not None:
        how = "RRT-Connect" if p.approach.used_rrt else "joint line"
        lines.append(f"approach: {p.approach.duration_s:.1f} s ({how})")
    lines.append(
        f"estimated scan: {_duration(est['total_s'])} (approach {_duration(est['approach_s'])}, "
        f"sweeps {_duration(est['sweeps_s'])} at {1e3 * speed:.0f} mm/s, transfers "
        f"{_duration(est['transfers_s'])})"
    )
    lines.append(f"planning took {p.timings_ms['total'] / 1e3:.2f} s")
    return lines


def _why_rejected(p: Any, limit: int = 3) -> str:
    """The most frequent rejection details."""
    counts: dict[str, int] = {}
    for r in p.cspace.rejected:
        key = f"{r.reason}: {r.detail}"
        counts[key] = counts.get(key, 0) + 1
    top = sorted(counts.items(), key=lambda kv: -kv[1])[:limit]
    return "; ".join(f"{n} × {k}" for k, n in top)


def register(app: typer.Typer) -> None:
    """Add the ``plan`` command to the root app."""

    @app.command("plan")
    def plan(
        capture: Annotated[Path, typer.Option("--capture", help="Capture directory.")],
        roi: Annotated[
            Path, typer.Option("--roi", help='roi.json: {"polygons": [[[u, v], ...]]} [px].')
        ],
        out: Annotated[Path, typer.Option("--out", help="Where to write plan.json.")],
        strategy: Annotated[
            str, typer.Option(help="First start: closest | longest | shortest.")
        ] = "longest",
        direction: Annotated[str, typer.Option(help="Raster lines along rows | cols.")] = "rows",
        spacing: Annotated[
            float, typer.Option("--spacing", help="Largest line spacing on the surface [m].")
        ] = 0.020,
        step: Annotated[
            float, typer.Option("--step", help="Largest waypoint step along a line [m].")
        ] = 0.010,
        locate: Annotated[
            str, typer.Option(help="large (keep the part nearest the camera) | none.")
        ] = "large",
        margin: Annotated[
            float, typer.Option("--margin", help="Collision safety margin [m].")
        ] = 0.01,
        standoff: Annotated[
            float,
            typer.Option(
                "--standoff", help="Approach end and transfer lift above the surface [m]."
            ),
        ] = 0.02,
        min_coverage: Annotated[
            float | None,
            typer.Option(
                "--min-coverage",
                min=0.0,
                max=1.0,
                help="Fail (exit 1, nothing written) when the plan covers less of the region [1]. "
                "Default 0.9 for cw_probe; 0 for tap_tester (a tap grid samples the region at "
                "its points, it does not sweep it).",
            ),
        ] = None,
        tool: Annotated[
            str,
            typer.Option(
                "--tool",
                help="Tool calibration the plan is for: cw_probe (UT probe, 25 mm face) | "
                "tap_tester (instrumented tapper, 12 mm face: each waypoint is a tap point; "
                "--spacing and --step [m] must be at least the face).",
            ),
        ] = "cw_probe",
        cell: Annotated[
            Path | None,
            typer.Option(
                "--cell",
                help="Station cell description (cell.yaml / cell.json, docs/collision.md): "
                "mounting plane and floor heights [m], unseen-space policy, free zones and "
                "fixtures (boxes, cylinders, table tops, platforms) in the robot base frame "
                "[m, rad]. Default: no fixtures, unseen space free.",
            ),
        ] = None,
    ) -> None:
        """Plan a collision-checked raster scan (plan.json, docs/plan-format.md).

        Exit status: 0 plan written; 1 the plan covers less than --min-coverage of the
        region or has no approach from the capture configuration (nothing written); 2 bad
        input (nothing written).
        """
        from rich.console import Console
        from rich.progress import Progress

        from backend.core.errors import HullscanError
        from backend.perception import load_capture, load_roi
        from backend.planning import load_cell, make_plan

        console = Console(stderr=True)
        try:
            if tool == "tap_tester":
                from backend.control import check_tap_grid

                check_tap_grid(spacing, step)
            cell_doc = load_cell(cell) if cell is not None else None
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
                    standoff_m=standoff,
                    tool=tool,
                    progress=progress,
                    cell=cell_doc,
                )
        except HullscanError as exc:
            typer.echo(f"error: {exc.message}; nothing written", err=True)
            raise typer.Exit(code=2) from exc
        share = float(p.meta["planned_fraction"])
        if min_coverage is None:
            min_coverage = 0.0 if tool == "tap_tester" else 0.9
        if p.approach is None:
            typer.echo(
                "error: no collision-free approach from the capture configuration: "
                f"{p.meta['approach_error']}; nothing written",
                err=True,
            )
            raise typer.Exit(code=1)
        if share < min_coverage:
            typer.echo(
                f"error: the plan covers {100 * share:.1f} % of the region, below "
                f"--min-coverage {100 * min_coverage:.0f} % ({p.meta['n_rejected']} waypoints "
                f"rejected: {_why_rejected(p)}); nothing written (--min-coverage 0 keeps it)",
                err=True,
            )
            raise typer.Exit(code=1)
        p.write(out)
        for line in _summary(p, out):
            typer.echo(line)
