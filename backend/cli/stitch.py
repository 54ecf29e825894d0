"""`hullscan stitch`: place a part's stations in one frame by the codes they saw."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer


def register(app: typer.Typer) -> None:
    """Add the ``stitch`` command to the root app."""
    app.command("stitch")(stitch)


def stitch(
    capture: Annotated[
        list[Path],
        typer.Option("--capture", help="A capture folder (repeat; several per station)."),
    ],
    out: Annotated[Path, typer.Option("--out", help="stitch.json to write.")],
    code_size: Annotated[
        float,
        typer.Option(
            "--code-size",
            help="Side of the codes' module grid [m] (the built-in scenes' codes: "
            "hull_section 0.1212).",
        ),
    ],
    method: Annotated[
        str, typer.Option("--method", help="thesis, pnp, plane or best (= plane).")
    ] = "best",
    refine: Annotated[
        str,
        typer.Option(
            "--refine", help="none (spanning tree only) or graph (pose graph over all links)."
        ),
    ] = "graph",
) -> None:
    """Link the stations of CAPTUREs through shared QR codes and write stitch.json."""
    from backend.core.errors import HullscanError
    from backend.perception import load_capture
    from backend.stitching import StationCapture, stitch_captures, stitch_document

    if method not in ("thesis", "pnp", "plane", "best"):
        typer.echo(f"error: --method must be thesis, pnp, plane or best, not {method!r}", err=True)
        raise typer.Exit(2)
    if refine not in ("none", "graph"):
        typer.echo(f"error: --refine must be none or graph, not {refine!r}", err=True)
        raise typer.Exit(2)
    captures, scenes = [], set()
    try:
        for d in capture:
            cap = load_capture(d)
            station = cap.meta.get("station")
            if station is None:
                typer.echo(f"error: {d}/camera.json names no station", err=True)
                raise typer.Exit(2)
            if cap.meta.get("scene"):
                scenes.add(str(cap.meta["scene"]))
            captures.append(
                StationCapture(
                    name=str(d),
                    station=str(station),
                    rgb=cap.rgb,
                    depth_m=cap.depth_m,
                    K=cap.intrinsics.K,
                    T_base_camera=cap.T_base_camera,
                )
            )
        if len(scenes) > 1:
            typer.echo(f"error: the captures come from different parts: {sorted(scenes)}", err=True)
            raise typer.Exit(2)
        result = stitch_captures(
            captures, code_size_m=code_size, method=method, pose_graph=refine == "graph"
        )
    except HullscanError as exc:
        typer.echo(f"error: {exc.message}", err=True)
        raise typer.Exit(2) from None
    doc = stitch_document(result)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc.model_dump(mode="json"), indent=2))
    g = result.graph
    typer.echo(
        f"wrote {out}: reference station {g.reference}, {len(doc.stations)} stations placed, "
        f"{len(doc.links)} links ({doc.method}, {doc.optimiser}), {len(doc.unlinked)} unlinked"
    )
    for s in doc.stations:
        typer.echo(
            f"  station {s.station}: σ {1e3 * s.sigma_t_m:.2f} mm, {1e3 * s.sigma_r_rad:.2f} mrad"
        )
    for u in doc.unlinked:
        typer.echo(f"  unlinked: stations {', '.join(u.stations)}: {u.reason}")
    for note in doc.notes:
        typer.echo(f"  note: {note}")
