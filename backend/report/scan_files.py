"""What a report reads from a scan directory (docs/scan-format.md), checked once."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from backend.ndt import SCALES

from .errors import ReportError

MAP_KINDS = tuple(SCALES)
"""Map kinds a report shows, in the order of the fixed scales (UT first, friction last)."""


@dataclass
class MapFile:
    """One map of the scan: its grid (for the coverage) and its PNG (for the page)."""

    kind: str
    image: np.ndarray
    count: np.ndarray
    cell_m: float
    display_range: tuple[float, float] | None
    display_unit: str | None
    png: bytes | None


@dataclass
class ScanFiles:
    """A scan directory's documents, read and checked."""

    directory: Path
    summary: dict[str, Any]
    gates: dict[str, Any] | None
    indications: dict[str, Any] | None
    maps: dict[str, MapFile] = field(default_factory=dict)
    probe: dict[str, float] = field(default_factory=dict)
    twin_ply: Path | None = None
    digests: list[tuple[str, int, str]] = field(default_factory=list)


def _json(path: Path, *, required: bool) -> dict[str, Any] | None:
    if not path.is_file():
        if required:
            raise ReportError(f"{path.parent} has no {path.name}: not a scan directory")
        return None
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ReportError(f"{path} is not a JSON document: {exc}") from exc
    if not isinstance(doc, dict):
        raise ReportError(f"{path} is not a JSON object")
    return doc


def _map(path: Path, kind: str) -> MapFile:
    try:
        with np.load(path, allow_pickle=False) as z:
            image = np.asarray(z["image"], dtype=np.float64)
            count = np.asarray(z["count"]) if "count" in z.files else np.isfinite(image)
            cell = float(np.asarray(z["cell_m"]))
            rng = (
                tuple(float(x) for x in np.asarray(z["display_range"]).reshape(-1)[:2])
                if "display_range" in z.files
                else None
            )
            unit = str(np.asarray(z["display_unit"])) if "display_unit" in z.files else None
    except (OSError, ValueError, KeyError) as exc:
        raise ReportError(f"{path} is not a map file (image, count, cell_m): {exc}") from exc
    if image.ndim != 2 or count.shape != image.shape:
        raise ReportError(f"{path}: image and count must be 2-D arrays of one shape")
    png = path.with_suffix(".png")
    return MapFile(
        kind,
        image,
        count,
        cell,
        (rng[0], rng[1]) if rng is not None and len(rng) == 2 else None,
        unit,
        png.read_bytes() if png.is_file() else None,
    )


def _probe(path: Path) -> dict[str, float]:
    if not path.is_file():
        return {}
    try:
        with np.load(path, allow_pickle=False) as z:
            n_ascans, n_samples = np.asarray(z["samples"]).shape  # decompressed once
            out = {"n_ascans": float(n_ascans), "n_samples": float(n_samples)}
            for key in ("frequency_hz", "sample_rate_hz"):
                if key in z.files:
                    out[key] = float(np.asarray(z[key]))
            if "T_base_tcp" in z.files and "segment" in z.files:
                p = np.asarray(z["T_base_tcp"])[:, :3, 3]
                seg = np.asarray(z["segment"])
                same = seg[1:] == seg[:-1]
                steps = np.linalg.norm(np.diff(p, axis=0), axis=1)[same]
                if steps.size:
                    out["ascan_spacing_m"] = float(np.median(steps))
                out["lines"] = float(np.unique(seg).size)
    except (OSError, ValueError, KeyError, IndexError) as exc:
        raise ReportError(f"{path} is not an A-scan file (samples, ...): {exc}") from exc
    return out


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def read_scan_files(directory: str | Path, digests: dict[str, str] | None = None) -> ScanFiles:
    """Read a scan directory for a report.

    ``digests`` (file name → SHA-256, e.g. the artifact store's names of the files) saves
    hashing the files it names; the others are hashed here.

    Raises:
        ReportError: ``directory`` is not a directory, has no summary.json, or holds a
            malformed JSON document, map or A-scan file.
    """
    d = Path(directory)
    if not d.is_dir():
        raise ReportError(f"scan directory {d} does not exist")
    summary = _json(d / "summary.json", required=True)
    assert summary is not None
    out = ScanFiles(
        directory=d,
        summary=summary,
        gates=_json(d / "gates.json", required=False),
        indications=_json(d / "indications.json", required=False),
        probe=_probe(d / "ascans.npz"),
    )
    for kind in MAP_KINDS:
        name = kind if kind.startswith("friction") else f"cscan_{kind}"
        path = d / f"{name}.npz"
        if path.is_file():
            out.maps[kind] = _map(path, kind)
    twin = d / "twin.ply"
    out.twin_ply = twin if twin.is_file() else None
    for f in sorted(p for p in d.iterdir() if p.is_file()):
        known = (digests or {}).get(f.name)
        out.digests.append((f.name, f.stat().st_size, known or _sha256(f)))
    return out
