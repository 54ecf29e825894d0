"""`hullscan regate`: remake a scan directory's UT maps with new gates (docs/ndt.md)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer


def register(app: typer.Typer) -> None:
    """Add the ``regate`` command to the root app."""
    app.command("regate")(regate)


def regate(
    scan: Annotated[Path, typer.Option("--scan", help="Scan directory (docs/scan-format.md).")],
    gates: Annotated[
        Path | None,
        typer.Option("--gates", help="Gate set JSON (docs/ndt.md); default: automatic gates."),
    ] = None,
    material: Annotated[
        str | None,
        typer.Option("--material", help="Part material (CFRP, GFRP); default: the recorded one."),
    ] = None,
) -> None:
    """Regate SCAN's stored A-scans: rewrite its C-scans, gates.json, indications.json and
    the twin's UT layers in place, without rescanning."""
    from backend.core.errors import HullscanError
    from backend.ndt import GateSet
    from backend.reconstruction import regate_scan_dir

    try:
        gs = None
        if gates is not None:
            try:
                doc = json.loads(gates.read_text(encoding="utf-8"))
            except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
                typer.echo(f"error: cannot read the gate set {gates}: {exc}", err=True)
                raise typer.Exit(code=2) from exc
            if not isinstance(doc, dict):
                typer.echo(f"error: {gates} must hold a JSON object", err=True)
                raise typer.Exit(code=2)
            gs = GateSet.from_dict(doc)
        res = regate_scan_dir(scan, gates=gs, material=material)
    except HullscanError as exc:
        typer.echo(f"error: {exc.message}", err=True)
        raise typer.Exit(code=2) from exc
    out = res.outputs
    typer.echo(
        f"regated {res.directory}: gain {out.gates.gain_db:.1f} dB, material "
        f"{out.material or 'none (no thickness map)'}, {len(out.indications)} indication(s), "
        f"{len(res.files)} files rewritten"
    )
