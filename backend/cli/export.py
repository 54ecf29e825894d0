"""`hullscan export nde`: a scan directory as an Open NDE 4.3.0 file (docs/nde-export.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

app = typer.Typer(
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    # help texts carry units in brackets ("[m/s]"), which rich markup would swallow
    rich_markup_mode=None,
)


@app.callback()
def export() -> None:
    """Export a scan directory to other formats."""


@app.command("nde")
def nde(
    scan: Annotated[Path, typer.Option("--scan", help="Scan directory (docs/scan-format.md).")],
    out: Annotated[Path, typer.Option("--out", help="The .nde file to write.")],
    material: Annotated[str, typer.Option("--material", help="Specimen material name.")] = "CFRP",
    velocity: Annotated[
        float, typer.Option("--velocity", help="Longitudinal velocity of the laminate [m/s].")
    ] = 2950.0,
    thickness: Annotated[
        float | None,
        typer.Option("--thickness", help="Laminate thickness [m]; default: from the back wall."),
    ] = None,
) -> None:
    """Write SCAN's A-scans and C-scans as an Open NDE 4.3.0 (.nde, HDF5) file."""
    from backend.core.errors import HullscanError
    from backend.ndt import NdeSpecimen, export_nde

    if not velocity > 0 or (thickness is not None and not thickness > 0):
        typer.echo("error: --velocity and --thickness must be > 0", err=True)
        raise typer.Exit(code=2)
    try:
        res = export_nde(
            scan, out, part=NdeSpecimen(name=material, velocity_m_s=velocity, thickness_m=thickness)
        )
    except HullscanError as exc:
        typer.echo(f"error: {exc.message}", err=True)
        raise typer.Exit(code=2) from exc
    except OSError as exc:
        typer.echo(f"error: cannot write {out}: {exc.strerror or exc}", err=True)
        raise typer.Exit(code=2) from exc
    u, v = res.shape_uv
    typer.echo(
        f"wrote {res.path}: {res.n_ascans} A-scans ({res.n_shown} on the {u} x {v} grid), "
        f"thickness {res.thickness_m * 1e3:.2f} mm"
    )
