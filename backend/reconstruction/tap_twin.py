"""Tap-scan C-scan files and the twin of a tapped region (SPEC §5.8, §5.11).

A tap scan has no laser track to mesh: the twin is built from the taps themselves. The tap
points' height above their best-fit plane is fitted as a quadratic in the map frame (a
plane with fewer than 6 taps), sampled every ``sample_m`` over the maps' grid (the taps ±
half a map cell, a quarter sample off the cell edges), and meshed like a scan twin
(:func:`.twin.build_twin`: ball pivoting, one Laplacian pass). Its layers are the smoothed
tap maps ``tap_<metric>`` (log10; a vertex takes the value of the map cell it projects
into), ``scanned`` (within ``half_width_m`` of a tap: half the diagonal of the planned
spacing × step cell) and ``indication`` (the 1-based index of the indication whose taps'
cells hold the vertex, 0 = none). Vertex colours show ``tap_q`` on
:func:`backend.ndt.colour_range`.

Files (``cscan_tap_<metric>.npz``): ``image`` (H, W) smoothed log10 map (row ↔ v, column ↔
u, the ``grid_<metric>`` of ``taps.npz``), ``count`` taps per cell, ``origin_m``, ``cell_m``,
``T_base_map`` (u, v, n columns; origin the taps' mean point), ``unit`` of the linear
value, ``log10`` (1), ``metric``; plus ``twin.ply`` / ``twin.glb``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from backend.core.arrays import F64
from backend.ndt import CScanGrid, TapMaps

from .errors import ReconstructionError
from .surface_map import SurfaceFrame
from .twin import Twin, build_twin

TAP_UNITS: dict[str, str] = {"tau": "s", "k": "N/m", "E": "Pa^2", "E_eps": "1", "q": "1"}
"""Unit of each tap metric's linear value (the maps hold its log10); ``q_full`` as ``q``."""


def tap_layer_name(metric: str) -> str:
    """Twin layer and file stem of a tap metric's map: ``tap_<metric>``."""
    return f"tap_{metric}"


def tap_frame(maps: TapMaps) -> SurfaceFrame:
    """The map frame of the tap maps: columns u, v, n, origin the taps' mean point.

    Raises:
        ReconstructionError: The taps do not span a plane (fewer than 3 or collinear).
    """
    c = maps.p.mean(axis=0)
    d = maps.p - c
    if len(d) < 3 or np.linalg.matrix_rank(d, tol=1e-6) < 2:
        raise ReconstructionError("the taps do not span a surface patch (need 3 non-collinear)")
    A, *_ = np.linalg.lstsq(d, maps.uv, rcond=None)  # uv = (p − c) @ [u v]
    u, v = A[:, 0] / np.linalg.norm(A[:, 0]), A[:, 1] / np.linalg.norm(A[:, 1])
    n = np.cross(u, v)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([u, v, n / np.linalg.norm(n)])
    T[:3, 3] = c
    return SurfaceFrame(T)


def tap_grids(maps: TapMaps) -> dict[str, CScanGrid]:
    """The smoothed log10 maps as C-scan grids by layer name (``tap_<metric>``)."""
    cell = maps.config.cell_m
    ij = np.floor((maps.uv - maps.origin_m) / cell + 1e-9).astype(np.int64)
    out: dict[str, CScanGrid] = {}
    for name, img in maps.grids.items():
        count = np.zeros(img.shape, dtype=np.int64)
        np.add.at(count, (ij[:, 1], ij[:, 0]), 1)
        out[tap_layer_name(name)] = CScanGrid(
            np.asarray(img, np.float64), maps.origin_m, cell, count
        )
    return out


def indication_cells(maps: TapMaps) -> F64:
    """(H, W) 1-based index of the indication whose taps lie in each cell; 0 = none."""
    shape = next(iter(maps.grids.values())).shape
    lab = np.zeros(shape, dtype=np.float64)
    ij = np.floor((maps.uv - maps.origin_m) / maps.config.cell_m + 1e-9).astype(np.int64)
    for i, ind in enumerate(maps.indications, start=1):
        sel = ij[ind.taps]
        lab[sel[:, 1], sel[:, 0]] = np.where(
            lab[sel[:, 1], sel[:, 0]] == 0, i, lab[sel[:, 1], sel[:, 0]]
        )
    return lab


def _height_fit(uv: F64, w: F64) -> F64:
    """Least-squares coefficients of w(u, v): quadratic with ≥ 6 taps, else a plane."""
    u, v = uv[:, 0], uv[:, 1]
    cols = [np.ones_like(u), u, v] + ([u * u, u * v, v * v] if len(u) >= 6 else [])
    coef, *_ = np.linalg.lstsq(np.column_stack(cols), w, rcond=None)
    return np.pad(coef, (0, 6 - len(coef)))


def tap_surface_samples(
    maps: TapMaps, frame: SurfaceFrame, *, sample_m: float = 0.005
) -> tuple[F64, F64]:
    """Surface samples (P, 3) and outward normals (P, 3) of the tapped region (base frame).

    Args:
        maps: The tap maps (points and their map coordinates).
        frame: Their map frame (:func:`tap_frame`).
        sample_m: Sample spacing in the map frame [m].
    """
    uv = frame.to_2d(maps.p)
    w = (maps.p - frame.T_base_map[:3, 3]) @ frame.normal_base
    a = _height_fit(uv, w)
    # the mapped cells: the maps' grid, in the taps' own frame (uv of the maps)
    shape = next(iter(maps.grids.values())).shape
    # a quarter sample off the cell edges, so no sample is ambiguous between two cells
    lo = maps.origin_m + 0.25 * sample_m
    hi = maps.origin_m + np.array([shape[1], shape[0]]) * maps.config.cell_m
    gu = np.arange(lo[0], hi[0], sample_m)
    gv = np.arange(lo[1], hi[1], sample_m)
    s = np.stack(np.meshgrid(gu, gv), axis=-1).reshape(-1, 2)
    su, sv = s[:, 0], s[:, 1]
    h = a[0] + a[1] * su + a[2] * sv + a[3] * su * su + a[4] * su * sv + a[5] * sv * sv
    dh_du = a[1] + 2 * a[3] * su + a[4] * sv
    dh_dv = a[2] + a[4] * su + 2 * a[5] * sv
    R = frame.T_base_map[:3, :3]
    pts = frame.to_3d(s, 0.0) + h[:, None] * R[:, 2]
    nrm = R[:, 2][None] - dh_du[:, None] * R[:, 0][None] - dh_dv[:, None] * R[:, 1][None]
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    return np.asarray(pts, np.float64), np.asarray(nrm, np.float64)


def build_tap_twin(
    maps: TapMaps,
    *,
    sample_m: float = 0.005,
    color_by: str = "tap_q",
    half_width_m: float | None = None,
) -> tuple[Twin, SurfaceFrame]:
    """The twin of the tapped region with the tap maps as layers, and its map frame.

    Args:
        maps: The tap maps.
        sample_m: Sample spacing of the surface [m].
        color_by: Layer the vertex colours show.
        half_width_m: Vertices farther from every tap are un-scanned [m]; default half the
            diagonal of the measured tap pitch (pass the planned grid's when known).

    Raises:
        ReconstructionError: The taps span no surface or the mesh could not be formed.
    """
    frame = tap_frame(maps)
    pts, nrm = tap_surface_samples(maps, frame, sample_m=sample_m)
    twin = build_twin(
        pts,
        nrm,
        probe_path_base=maps.p,
        probe_half_width_m=(
            0.5 * float(np.hypot(*maps.pitch_m)) if half_width_m is None else half_width_m
        ),
        grids=tap_grids(maps),
        frame=frame,
        indication_labels=indication_cells(maps),
        color_by=color_by,
    )
    return twin, frame


def write_tap_layers(
    maps: TapMaps,
    directory: str | Path,
    *,
    twin: bool = True,
    half_width_m: float | None = None,
) -> tuple[dict[str, Path], dict[str, Any]]:
    """Write ``cscan_tap_<metric>.npz`` per map and the twin (see the module docstring).

    ``half_width_m``: the twin's un-scanned distance from the taps (:func:`build_tap_twin`).

    Returns:
        (files by name, the twin's summary: vertex/face counts and layer names, or its
        error message).
    """
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    frame = tap_frame(maps)
    files: dict[str, Path] = {}
    for name, g in tap_grids(maps).items():
        metric = name.removeprefix("tap_")
        path = d / f"cscan_{name}.npz"
        np.savez_compressed(
            path,
            image=g.image,
            count=g.count,
            origin_m=g.origin_m,
            cell_m=np.array(g.cell_m),
            T_base_map=frame.T_base_map,
            unit=np.array(TAP_UNITS.get(metric, TAP_UNITS["q"])),
            log10=np.array(1),
            metric=np.array(metric),
        )
        files[path.name] = path
    info: dict[str, Any] = {}
    if twin:
        try:
            tw, _ = build_tap_twin(maps, half_width_m=half_width_m)
            ply, glb = tw.export(d)
            files["twin.ply"], files["twin.glb"] = ply, glb
            info = {
                "vertices": len(tw.mesh.vertices),
                "faces": len(tw.mesh.faces),
                "scanned_vertex_fraction": float(tw.layers["scanned"].mean()),
                "layers": sorted(tw.layers),
                "color_by": tw.color_by,
            }
        except ReconstructionError as exc:
            info = {"error": exc.message}
    return files, info
