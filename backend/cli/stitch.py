"""`hullscan stitch`: place a part's stations in one frame by the codes they saw."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer


def register(app: typer.Typer) -> None:
    """Add the ``stitch`` and ``hull-twin`` commands to the root app."""
    app.command("stitch")(stitch)
    app.command("hull-twin")(hull_twin)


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


def hull_twin(
    stitch_json: Annotated[Path, typer.Option("--stitch", help="stitch.json of the stations.")],
    scan: Annotated[
        list[str],
        typer.Option("--scan", help="STATION=DIR: a station's scan folder (repeat)."),
    ],
    out: Annotated[Path, typer.Option("--out", help="Folder for hull_twin.ply/.glb/.json.")],
) -> None:
    """Merge the stations' scan twins into one hull twin in stitch.json's reference frame."""
    import numpy as np
    from pydantic import ValidationError

    from backend.core.errors import HullscanError
    from backend.formats import StitchDocument, first_error
    from backend.reconstruction import StationTwin, load_twin, merge_twins

    try:
        doc = StitchDocument.model_validate_json(stitch_json.read_bytes())
    except OSError as exc:
        typer.echo(f"error: cannot read {stitch_json}: {exc.strerror}", err=True)
        raise typer.Exit(2) from None
    except ValidationError as exc:
        where, msg = first_error(exc)
        typer.echo(f"error: {stitch_json}: {where}: {msg}", err=True)
        raise typer.Exit(2) from None
    placed = {s.station: np.asarray(s.T_ref_base, dtype=np.float64) for s in doc.stations}
    twins = []
    try:
        for item in scan:
            name, sep, folder = item.partition("=")
            if not sep or not name or not folder:
                typer.echo(f"error: --scan takes STATION=DIR, got {item!r}", err=True)
                raise typer.Exit(2)
            if name not in placed:
                known = ", ".join(sorted(placed))
                typer.echo(
                    f"error: station {name!r} is not placed in {stitch_json} (placed: {known})",
                    err=True,
                )
                raise typer.Exit(2)
            twins.append(StationTwin(name, load_twin(Path(folder) / "twin.ply"), placed[name]))
        hull = merge_twins(twins)
    except HullscanError as exc:
        typer.echo(f"error: {exc.message}", err=True)
        raise typer.Exit(2) from None
    ply, glb = hull.twin.export(out, stem="hull_twin")
    summary = {
        "reference": doc.reference,
        "stations": hull.stations,
        "area_m2": hull.area_m2,
        "overlap_m2": hull.overlap_m2,
        "vertices": len(hull.twin.mesh.vertices),
        "triangles": len(hull.twin.mesh.faces),
    }
    (out / "hull_twin.json").write_text(json.dumps(summary, indent=2))
    a = hull.area_m2
    typer.echo(
        f"wrote {ply} and {glb}: {len(hull.stations)} stations, {a['total']:.3f} m², "
        f"{a['scanned']:.3f} m² scanned, {a['unscanned']:.3f} m² not scanned, "
        f"{hull.overlap_m2:.3f} m² scanned twice"
    )
