"""`hullscan csfa`: autonomous surface discovery (CSFA, thesis ch. 3) in the simulated cell.

The start is a base-frame point (``--start-point X Y Z``) or a pixel of a capture
(``--start-pixel U V --capture DIR``: the capture's depth there, with the normal of the
cloud around it). Writes DIR as docs/csfa-format.md describes.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

if TYPE_CHECKING:
    from backend.core.arrays import F64


def register(app: typer.Typer) -> None:
    """Add the ``csfa`` command to the root app."""
    app.command("csfa")(csfa)


def start_from_pixel(capture_dir: Path, u: float, v: float) -> tuple[F64, F64]:
    """Base-frame start point (3,) and outward normal (3,) at pixel (u, v) of a capture.

    Raises:
        CsfaInputError: If the pixel is outside the image or has no depth.
    """
    import numpy as np

    from backend.csfa import CsfaInputError
    from backend.perception import cloud_from_capture, estimate_normals_at, load_capture

    cap = load_capture(capture_dir)
    h, w = cap.depth_m.shape
    iu, iv = round(u), round(v)
    if not (0 <= iu < w and 0 <= iv < h):
        raise CsfaInputError(
            f"start pixel must lie in the {w}x{h} image, got ({u}, {v})", field="start_pixel"
        )
    z = float(cap.depth_m[iv, iu])
    if z <= 0:
        raise CsfaInputError(
            f"start pixel ({u}, {v}) has no depth: pick a pixel on the part", field="start_pixel"
        )
    K = cap.intrinsics.K
    p_cam = np.array([(iu - K[0, 2]) * z / K[0, 0], (iv - K[1, 2]) * z / K[1, 1], z, 1.0])
    p = (cap.T_base_camera @ p_cam)[:3]
    est = estimate_normals_at(cloud_from_capture(cap), p[None], 0.02)
    n = est.normals[0]
    if not np.all(np.isfinite(n)):
        n = np.array([0.0, 0.0, 1.0])
    return p, n / np.linalg.norm(n)


def csfa(
    scene: Annotated[str, typer.Option("--scene", help="Built-in scene name or scene file.")],
    out: Annotated[Path, typer.Option("--out", help="Output directory.")],
    station: Annotated[str, typer.Option("--station", help="Station index or name.")] = "0",
    start_point: Annotated[
        tuple[float, float, float] | None,
        typer.Option("--start-point", help="First surface point X Y Z [m, base frame]."),
    ] = None,
    start_pixel: Annotated[
        tuple[float, float] | None,
        typer.Option("--start-pixel", help="First surface point as pixel U V of --capture."),
    ] = None,
    capture: Annotated[
        Path | None, typer.Option("--capture", help="Capture directory of --start-pixel.")
    ] = None,
    spacing: Annotated[float, typer.Option("--spacing", help="Step λ [m].")] = 0.03,
    kappa_max: Annotated[
        float, typer.Option("--kappa-max", help="Largest expected curvature [1/m].")
    ] = 3.5,
    voxel: Annotated[
        float | None, typer.Option("--voxel", help="Voxel [m] (default: Eq. 3.11b).")
    ] = None,
    standoff: Annotated[
        float, typer.Option("--standoff", help="Tcp height over the surface [m].")
    ] = 0.001,
    reference: Annotated[
        tuple[float, float, float],
        typer.Option("--reference", help="Raster direction X Y Z (Gram–Schmidt reference)."),
    ] = (1.0, 0.0, 0.0),
    seed: Annotated[int, typer.Option("--seed", help="Noise seed.")] = 0,
    measure_on_move: Annotated[
        bool,
        typer.Option(
            "--measure-on-move/--stop-at-points",
            help="Read the lasers while moving between neighbours, or stop at every point.",
        ),
    ] = True,
) -> None:
    """Discover SCENE's reachable surface from one point with the tool's lasers."""
    import numpy as np
    from rich.progress import Progress, TextColumn

    from backend.core.errors import HullscanError
    from backend.csfa import CsfaConfig, validate, write_csfa_dir
    from backend.robot import load_tool_calibration
    from sim.csfa_run import csfa_cell, run_in_cell, truth_errors, write_truth
    from sim.scene import load_scene

    def fail(msg: str) -> None:
        typer.echo(f"error: {msg}", err=True)
        raise typer.Exit(code=2)

    if (start_point is None) == (start_pixel is None):
        fail("give exactly one of --start-point X Y Z or --start-pixel U V (with --capture)")
    if start_pixel is not None and capture is None:
        fail("--start-pixel needs --capture DIR")
    cfg = CsfaConfig(
        spacing_m=spacing,
        kappa_max=kappa_max,
        voxel_m=voxel,
        standoff_m=standoff,
        reference=reference,
        measure_on_move=measure_on_move,
    )
    try:
        sc = load_scene(scene)
        k = sc.station_index(station)
        validate(cfg, load_tool_calibration("cw_probe"))  # the cell's tool, before building it
        if start_pixel is not None and capture is not None:
            p0, n0 = start_from_pixel(capture, *start_pixel)
        else:
            p0, n0 = np.asarray(start_point, dtype=np.float64), np.array([0.0, 0.0, 1.0])
        cell = csfa_cell(sc, k, seed=seed, start_point=p0)
        with Progress(TextColumn("{task.description}")) as bar:
            task = bar.add_task("csfa: starting")

            def on_progress(n: int, n_open: int, t_s: float) -> None:
                bar.update(task, description=f"csfa: {n} points, {n_open} open, {t_s:.0f} s")

            res = run_in_cell(cell, p0, config=cfg, start_normal=n0, on_progress=on_progress)
    except HullscanError as exc:
        fail(exc.message)
        return
    write_truth(cell, out)
    summary = write_csfa_dir(
        res, out, scene=sc.name, station=k, truth=truth_errors(cell, res.p, res.n)
    )
    typer.echo(json.dumps(summary, indent=2))
    typer.echo(str(out))
