"""The inspection report of a session: its stations in one frame, the links between them,
the hull twin, then each station's scan (coverage, maps, indications, files)."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from backend.reconstruction import colour_twin, load_twin

from .html import Section, esc, figure, kv_table, num, page, table
from .scan_files import read_scan_files
from .scan_report import NOT_RECORDED, ReportMeta, coverage, indications, maps, traceability
from .twin_view import png_bytes, render_twin


@dataclass(frozen=True)
class StationScan:
    """One station of the session and the scan directory of its newest completed scan."""

    station: str
    scan_dir: Path | None
    scan_id: str | None = None
    digests: dict[str, str] | None = None
    """SHA-256 of the directory's files where already known (the artifact store's names)."""


def _identification(
    meta: ReportMeta, started: datetime | None, finished: datetime | None
) -> Section:
    def t(x: datetime | None) -> str:
        return esc(x.astimezone(UTC).strftime("%Y-%m-%d %H:%M UTC")) if x else NOT_RECORDED

    qr = ", ".join(esc(q) for q in meta.qr_payloads) if meta.qr_payloads else NOT_RECORDED
    rows = [
        ("Part", esc(meta.part_name) if meta.part_name else NOT_RECORDED),
        ("QR code", qr),
        ("Part id", esc(meta.part_id) if meta.part_id else NOT_RECORDED),
        ("Session", esc(meta.session_id) if meta.session_id else NOT_RECORDED),
        ("Operator", esc(meta.operator) if meta.operator else NOT_RECORDED),
        ("Procedure", esc(meta.procedure) if meta.procedure else NOT_RECORDED),
        ("Started", t(started)),
        ("Finished", t(finished) if finished else '<span class="muted">open</span>'),
    ]
    if meta.notes:
        rows.append(("Notes", esc(meta.notes)))
    return Section("identification", "Identification", kv_table(rows))


def _stations(stations: list[StationScan], stitch: dict[str, Any] | None) -> Section:
    placed = {s["station"]: s for s in (stitch or {}).get("stations", []) if isinstance(s, dict)}
    rows = []
    for st in stations:
        p = placed.get(st.station)
        if p is not None:
            T = np.asarray(p.get("T_ref_base"), dtype=np.float64)
            where = ", ".join(num(v, 0, 1e3) for v in T[:3, 3]) if T.shape == (4, 4) else "—"
            sig = f"{num(p.get('sigma_t_m'), 1, 1e3)} mm / {num(p.get('sigma_r_rad'), 1, 1e3)} mrad"
        else:
            where, sig = '<span class="warn">not placed</span>', "—"
        scan = (
            esc(st.scan_id)
            if st.scan_dir is not None
            else '<span class="warn">no completed scan</span>'
        )
        rows.append([esc(st.station), where, sig, scan])
    body = table(
        ["station", "base in the reference frame [mm]", "σ (position / rotation)", "scan"], rows
    )
    if stitch is None:
        body += '<p class="warn">The session has not been stitched: stations are in their own frames.</p>'
    else:
        body += f'<p class="muted">Reference station {esc(stitch.get("reference"))}; method {esc(stitch.get("method"))}, optimiser {esc(stitch.get("optimiser"))}.</p>'
    return Section("stations", "Stations", body)


def _links(stitch: dict[str, Any] | None) -> Section:
    if stitch is None:
        return Section("links", "Links between stations", '<p class="warn">Not stitched.</p>')
    rows = [
        [
            esc(link.get("a")),
            esc(link.get("b")),
            esc(link.get("marker")),
            esc(link.get("method")),
            num(link.get("range_m"), 2),
            num(link.get("sigma_t_m"), 2, 1e3),
            num(link.get("sigma_r_rad"), 2, 1e3),
            num(link.get("ssim"), 3),
            "yes" if link.get("in_tree") else "no",
        ]
        for link in stitch.get("links", [])
        if isinstance(link, dict)
    ]
    body = table(
        ["a", "b", "code", "method", "range [m]", "σ [mm]", "σ [mrad]", "SSIM", "in tree"],
        rows,
        numeric=5,
    )
    for u in stitch.get("unlinked", []) or []:
        if isinstance(u, dict):
            body += f'<p class="warn">Unlinked stations {esc(", ".join(map(str, u.get("stations", []))))}: {esc(u.get("reason"))}</p>'
    for note in stitch.get("notes", []) or []:
        body += f'<p class="muted">{esc(note)}</p>'
    return Section("links", "Links between stations", body)


def _hull(ply: Path | None, metrics: dict[str, Any] | None) -> Section:
    if ply is None:
        return Section(
            "hull",
            "Hull twin",
            '<p class="warn">No hull twin yet: run the hull_twin job after the stitch.</p>',
        )
    twin = load_twin(ply)
    layer = next((k for k in ("thickness", "amplitude") if k in twin.layers), "scanned")
    colour_twin(twin.mesh, twin.layers, layer)
    m = metrics or {}
    area = m.get("area_m2") or {}
    rows = [
        ("Stations merged", esc(", ".join(map(str, m.get("stations", []))) or "—")),
        (
            "Stations without a scan",
            esc(", ".join(map(str, m.get("stations_without_scan", []))) or "none"),
        ),
        (
            "Area scanned / not scanned / total",
            f"{num(area.get('scanned'), 3)} / {num(area.get('unscanned'), 3)} / {num(area.get('total'), 3)} m²"
            if isinstance(area, dict)
            else "—",
        ),
        ("Scanned by two stations", f"{num(m.get('overlap_m2'), 3)} m²"),
    ]
    caption = f"The hull twin in the reference frame, coloured by {layer}; magenta: not scanned (gaps between stations)."
    return Section(
        "hull",
        "Hull twin",
        kv_table(rows) + figure(png_bytes(render_twin(twin)), caption, "hull twin view"),
    )


def _station_sections(st: StationScan) -> list[Section]:
    if st.scan_dir is None:
        return [
            Section(
                f"station-{st.station}",
                f"Station {st.station}",
                '<p class="warn">No completed scan.</p>',
            )
        ]
    files = read_scan_files(st.scan_dir, st.digests)
    out = []
    for s in (coverage(files), maps(files), indications(files), traceability(files)):
        out.append(
            Section(f"station-{st.station}-{s.key}", f"Station {st.station} — {s.title}", s.body)
        )
    return out


def session_report(
    meta: ReportMeta,
    stations: list[StationScan],
    *,
    stitch: dict[str, Any] | None = None,
    hull_ply: Path | None = None,
    hull_metrics: dict[str, Any] | None = None,
    started: datetime | None = None,
    finished: datetime | None = None,
    now: datetime | None = None,
) -> str:
    """A session's report as one self-contained HTML page.

    Raises:
        ReportError: A station's scan directory is not readable.
    """
    sections = [
        _identification(meta, started, finished),
        _stations(stations, stitch),
        _links(stitch),
        _hull(hull_ply, hull_metrics),
    ]
    for st in stations:
        sections += _station_sections(st)
    made = (now or datetime.now(UTC)).strftime("%Y-%m-%d %H:%M UTC")
    title = f"Inspection report — {meta.part_name or 'unnamed part'}"
    sub = f"session {meta.session_id or ''}, {len(stations)} station(s); report made {made}"
    return page(title, sub, sections, f"hullscan inspection report, made {made}.")
