"""Export a scan directory (docs/scan-format.md) to an Open NDE 4.3.0 file (HDF5, ``.nde``).

Layout (docs/nde-export.md): ``/Properties`` and ``/Public/Setup`` are UTF-8 JSON strings
(:mod:`.nde_setup`); group 0 holds the A-scans and the C-scans under
``/Public/Groups/0/Datasets/{id}-{DataClass}``; everything that is not a format data class
(probe poses, the map frame, the offset and friction maps, summary.json) is under
``/Private/hullscan``.

The grid. The A-scans are fired every few millimetres of travel at irregular surface
positions; the format's Paintbrush storage wants them on a regular (U, V) grid. The export
uses the grid the scan's C-scans already live on: the map frame of the scan directory
(best-fit plane of the contact path, x = mean travel direction, y = line to line), so that
U = map x, V = map y, cells of ``cell_m`` (2 mm) with cell (0, 0) at ``origin_m``, and a
C-scan pixel and the A-scans below it share one (u, v) index. (A per-line/per-index grid would
hold every A-scan but give the U axis no length unit, and the C-scans would not line up.) Each
A-scan goes to the cell its probe position projects into, exactly as the C-scans were binned
(``floor((p - origin) / cell + 1e-9)``). Where several A-scans fall in one cell (the probe
slowing at a line end, lines overlapping) the cell shows the last one fired (Paintbrush:
later data paints over earlier); the others, and any outside the grid, are kept under
``/Private/hullscan/ascans/hidden_*``, so every A-scan of the scan is in the file.
A cell without an A-scan reads 0 with ``AScanStatus`` hasData = 0. The C-scans are the scan
directory's images as they are (the mean of the gate values of the A-scans in the cell), NaN
where not measured, with a ``CScanStatus`` from each image's ``count``.

Every two-dimensional array in the file is indexed ``[u, v]`` (the scan directory's images
are ``[row = v, column = u]``: the export transposes them).
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from backend.core.arrays import F64, I64

from .errors import NdeExportError
from .nde_gates import GateSettings, gate_layout
from .nde_setup import (
    CSCAN_LAYERS,
    GridAxes,
    NdeProbe,
    NdeSpecimen,
    dataset_path,
    properties_document,
    setup_document,
)

REQUIRED_FILES = ("ascans.npz", *(f"cscan_{layer}.npz" for layer, *_ in CSCAN_LAYERS))
PRIVATE_MAPS = ("cscan_offset", "friction", "friction_relative")
"""Maps of the scan directory that go under ``/Private/hullscan/maps`` when present."""
PRIVATE = "/Private/hullscan"


@dataclass(frozen=True)
class ScanMap:
    """One map file of the scan directory (``image`` and ``count`` (H, W), row = map y)."""

    image: F64
    count: I64
    origin_m: F64
    cell_m: float
    T_base_map: F64
    unit: str


class ScanAscans(NamedTuple):
    """``ascans.npz``: samples (M, S), T_base_tcp (M, 4, 4), rates [Hz], optional (M,) rows."""

    samples: np.ndarray
    T_base_tcp: F64
    sample_rate_hz: float
    frequency_hz: float
    extra: dict[str, np.ndarray]


@dataclass(frozen=True)
class NdeExport:
    """What :func:`export_nde` wrote.

    Attributes:
        path: The .nde file.
        shape_uv: (U, V) grid size.
        n_ascans: A-scans of the scan.
        n_shown: A-scans shown in the AScanAmplitude grid (the rest are under /Private).
        thickness_m: Plate thickness written to the Setup [m].
        properties: The /Properties document.
        setup: The /Public/Setup document.
    """

    path: Path
    shape_uv: tuple[int, int]
    n_ascans: int
    n_shown: int
    thickness_m: float
    properties: dict[str, Any]
    setup: dict[str, Any]


def _load(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: np.asarray(z[k]) for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise NdeExportError(f"{path.name}: not a readable .npz file: {exc}") from exc


def _need(arrays: dict[str, np.ndarray], keys: tuple[str, ...], name: str) -> None:
    missing = [k for k in keys if k not in arrays]
    if missing:
        raise NdeExportError(f"{name} lacks {', '.join(missing)} (has {sorted(arrays)})")


def load_ascans(path: Path) -> ScanAscans:
    """Read and check ``ascans.npz``.

    Raises:
        NdeExportError: Missing keys, no A-scans, or shapes that disagree.
    """
    a = _load(path)
    _need(a, ("samples", "T_base_tcp", "sample_rate_hz", "frequency_hz"), path.name)
    x, T = a["samples"], a["T_base_tcp"]
    if x.ndim != 2 or x.shape[1] < 4:
        raise NdeExportError(f"ascans.npz samples must be (M, S) with S >= 4, got {x.shape}")
    m = x.shape[0]
    if m == 0:
        raise NdeExportError("ascans.npz holds no A-scans (samples has 0 rows)")
    if T.shape != (m, 4, 4):
        raise NdeExportError(f"ascans.npz T_base_tcp must be ({m}, 4, 4), got {T.shape}")
    extra: dict[str, np.ndarray] = {k: a[k] for k in ("t", "waypoint", "segment") if k in a}
    for k, v in extra.items():
        if v.shape != (m,):
            raise NdeExportError(f"ascans.npz {k} must be ({m},), got {v.shape}")
    fs, f0 = float(a["sample_rate_hz"]), float(a["frequency_hz"])
    if not (np.isfinite(fs) and fs > 0 and np.isfinite(f0) and f0 > 0):
        raise NdeExportError(
            f"ascans.npz sample_rate_hz and frequency_hz must be > 0, got {fs} and {f0}"
        )
    return ScanAscans(x, np.asarray(T, dtype=np.float64), fs, f0, extra)


def load_map(path: Path) -> ScanMap:
    """Read and check one map ``.npz`` (``image``, ``count``, ``origin_m``, ``cell_m``,
    ``T_base_map``, ``unit``); an amplitude map in % FSH comes back in the A-scans' raw
    envelope units (``image / (100·10^(gain_db/20))``)."""
    a = _load(path)
    _need(a, ("image", "count", "origin_m", "cell_m", "T_base_map"), path.name)
    img, count = np.asarray(a["image"], dtype=np.float64), a["count"]
    if img.ndim != 2 or count.shape != img.shape:
        raise NdeExportError(
            f"{path.name}: image and count must be one (H, W) shape, "
            f"got {img.shape} and {count.shape}"
        )
    origin, T = np.asarray(a["origin_m"], dtype=np.float64), a["T_base_map"]
    cell = float(a["cell_m"])
    if origin.shape != (2,) or T.shape != (4, 4) or not cell > 0:
        raise NdeExportError(
            f"{path.name}: origin_m must be (2,), T_base_map (4, 4) and cell_m > 0, "
            f"got {origin.shape}, {T.shape} and {cell}"
        )
    unit = str(a["unit"]) if "unit" in a else ""
    if unit == "%FSH":
        # The A-scans' scale: the C-scan peaks and the A-scans share one amplitude axis.
        if "gain_db" not in a:
            raise NdeExportError(f"{path.name}: a map in %FSH must record its gain_db")
        img = img / (100.0 * 10.0 ** (float(a["gain_db"]) / 20.0))
        unit = ""
    return ScanMap(img, count.astype(np.int64), origin, cell, T.astype(np.float64), unit)


def _same_grid(maps: dict[str, ScanMap]) -> ScanMap:
    ref_name, ref = next(iter(maps.items()))
    for name, m in maps.items():
        if (
            m.image.shape != ref.image.shape
            or m.cell_m != ref.cell_m
            or not np.allclose(m.origin_m, ref.origin_m, rtol=0, atol=1e-12)
            or not np.allclose(m.T_base_map, ref.T_base_map, rtol=0, atol=1e-12)
        ):
            raise NdeExportError(
                f"{name}.npz and {ref_name}.npz are not on one grid: shapes {m.image.shape} "
                f"and {ref.image.shape}, cells {m.cell_m} and {ref.cell_m} m (origin and "
                "T_base_map must match too)"
            )
    return ref


def ascan_cells(T_base_tcp: F64, grid: ScanMap) -> I64:
    """(M, 2) (u, v) cell of each A-scan's probe position, (-1, -1) outside the grid."""
    R, t = grid.T_base_map[:3, :3], grid.T_base_map[:3, 3]
    p2 = (T_base_tcp[:, :3, 3] - t) @ R[:, :2]
    uv = np.floor((p2 - grid.origin_m) / grid.cell_m + 1e-9).astype(np.int64)
    h, w = grid.image.shape
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    uv[~inside] = -1
    return uv


def shown_index(cells: I64, shape_uv: tuple[int, int]) -> I64:
    """(U, V) index of the A-scan a cell shows (the last fired into it), -1 for none."""
    shown = np.full(shape_uv, -1, dtype=np.int64)
    ok = cells[:, 0] >= 0
    np.maximum.at(shown, (cells[ok, 0], cells[ok, 1]), np.flatnonzero(ok))
    return shown


def _json_dataset(h5: Any, name: str, text: str) -> None:
    import h5py

    data = text.encode("utf-8")
    h5.create_dataset(name, data=data, dtype=h5py.string_dtype("utf-8", len(data)))


def _firing_rate(extra: dict[str, np.ndarray]) -> float:
    t = extra.get("t")
    if t is None or t.shape[0] < 2:
        return 1.0
    dt = np.diff(np.asarray(t, dtype=np.float64))
    dt = dt[np.isfinite(dt) & (dt > 0)]
    return float(1.0 / np.median(dt)) if dt.size else 1.0


def _write_private(
    h5: Any,
    scan_dir: Path,
    asc: ScanAscans,
    cells: I64,
    shown: I64,
    grid: ScanMap,
    maps: dict[str, ScanMap],
) -> None:
    g = h5.create_group(f"{PRIVATE}/ascans")
    g.create_dataset("index", data=shown)
    g.create_dataset("cell_uv", data=cells)
    g.create_dataset("T_base_tcp", data=asc.T_base_tcp)
    for k, v in asc.extra.items():
        g.create_dataset(k, data=v)
    hidden = np.setdiff1d(np.arange(asc.samples.shape[0]), shown[shown >= 0])
    g.create_dataset("hidden_index", data=hidden.astype(np.int64))
    g.create_dataset("hidden_samples", data=np.asarray(asc.samples[hidden], dtype=np.float32))
    m = h5.create_group(f"{PRIVATE}/map")
    m.create_dataset("T_base_map", data=grid.T_base_map)
    m.create_dataset("origin_m", data=grid.origin_m)
    m.attrs["cell_m"] = grid.cell_m
    m.attrs["frame"] = "u = map x (mean travel), v = map y, w = -map z (into the part)"
    for name, mp in maps.items():
        mg = h5.create_group(f"{PRIVATE}/maps/{name}")
        mg.create_dataset("image", data=mp.image.T)
        mg.create_dataset("count", data=mp.count.T)
        mg.attrs["unit"] = mp.unit
    summary = scan_dir / "summary.json"
    if summary.is_file():
        _json_dataset(h5, f"{PRIVATE}/summary", summary.read_text(encoding="utf-8"))


def export_nde(
    scan_dir: str | os.PathLike[str],
    out_path: str | os.PathLike[str],
    *,
    part: NdeSpecimen | None = None,
    probe: NdeProbe | None = None,
    gates: GateSettings | None = None,
    created: datetime | None = None,
) -> NdeExport:
    """Write a scan directory's A-scans and C-scans as an Open NDE 4.3.0 file.

    Args:
        scan_dir: The scan directory (``ascans.npz``, ``cscan_amplitude.npz``,
            ``cscan_backwall.npz``, ``cscan_tof.npz``; optionally ``cscan_offset.npz``,
            ``friction*.npz``, ``summary.json``).
        out_path: The .nde file (written to a temporary name, then renamed).
        part: The specimen; default CFRP with the thickness measured from the back wall.
        probe: The probe; default the ``cw_probe`` tool.
        gates: The gate rules the C-scans were made with.
        created: Creation time written to /Properties (default now, UTC).

    Returns:
        :class:`NdeExport`.

    Raises:
        NdeExportError: The directory is missing, has no A-scans, lacks a required file or
            holds arrays whose shapes disagree.
    """
    import h5py

    d = Path(scan_dir)
    if not d.is_dir():
        raise NdeExportError(f"scan directory {d} does not exist", field="scan_dir")
    if not (d / "ascans.npz").is_file():
        raise NdeExportError(
            f"scan directory {d} has no A-scans (ascans.npz): only a scan with UT data "
            "can be exported to Open NDE",
            field="scan_dir",
        )
    missing = [f for f in REQUIRED_FILES if not (d / f).is_file()]
    if missing:
        raise NdeExportError(
            f"scan directory {d} lacks {', '.join(missing)} (an export needs "
            f"{', '.join(REQUIRED_FILES)})",
            field="scan_dir",
        )
    asc = load_ascans(d / "ascans.npz")
    public = {layer: load_map(d / f"cscan_{layer}.npz") for layer, *_ in CSCAN_LAYERS}
    private = {n: load_map(d / f"{n}.npz") for n in PRIVATE_MAPS if (d / f"{n}.npz").is_file()}
    grid = _same_grid({f"cscan_{k}": v for k, v in public.items()} | private)
    h, w = grid.image.shape
    cells = ascan_cells(asc.T_base_tcp, grid)
    shown = shown_index(cells, (w, h))

    settings = gates or GateSettings()
    specimen = part or NdeSpecimen()
    pr = probe or NdeProbe()
    layout = gate_layout(asc.samples, asc.sample_rate_hz, settings)
    thickness = specimen.thickness_m
    if thickness is None:
        thickness = specimen.velocity_m_s * layout.backwall_s / 2.0
    if not thickness > 0:
        raise NdeExportError(f"specimen thickness must be > 0 m, got {thickness}", field="part")
    peaks = [np.nanmax(m.image, initial=0.0) for m in (public["amplitude"], public["backwall"])]
    full_scale = float(max(1.0, float(np.max(np.abs(asc.samples))), *peaks))
    axes = GridAxes((float(grid.origin_m[0]), float(grid.origin_m[1])), grid.cell_m, (w, h))
    n_samples = asc.samples.shape[1]
    setup = setup_document(
        grid=axes,
        n_samples=n_samples,
        sample_rate_hz=asc.sample_rate_hz,
        frequency_hz=asc.frequency_hz,
        acquisition_rate_hz=_firing_rate(asc.extra),
        full_scale=full_scale,
        layout=layout,
        specimen=specimen,
        thickness_m=float(thickness),
        probe=pr,
        gates=settings,
    )
    properties = properties_document(created or datetime.now(UTC))

    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    try:
        with h5py.File(tmp, "w") as h5:
            _json_dataset(h5, "Properties", json.dumps(properties, indent=2))
            _json_dataset(h5, "Public/Setup", json.dumps(setup, indent=2))
            ds = h5.create_dataset(
                dataset_path(0, "AScanAmplitude"),
                shape=(w, h, n_samples),
                dtype=np.float32,
                chunks=(1, 1, n_samples),
                fillvalue=0.0,
                compression="gzip",
                compression_opts=4,
            )
            for u, v in np.argwhere(shown >= 0):
                ds[u, v, :] = asc.samples[shown[u, v]]
            h5.create_dataset(dataset_path(1, "AScanStatus"), data=(shown >= 0).astype(np.uint8))
            for k, (layer, data_class, *_rest) in enumerate(CSCAN_LAYERS):
                m = public[layer]
                h5.create_dataset(dataset_path(2 + 2 * k, data_class), data=m.image.T)
                status = (m.count.T > 0).astype(np.uint8)
                h5.create_dataset(dataset_path(3 + 2 * k, "CScanStatus"), data=status)
            _write_private(h5, d, asc, cells, shown, grid, private)
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return NdeExport(
        path=out,
        shape_uv=(w, h),
        n_ascans=int(asc.samples.shape[0]),
        n_shown=int(np.count_nonzero(shown >= 0)),
        thickness_m=float(thickness),
        properties=properties,
        setup=setup,
    )
