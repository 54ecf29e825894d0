"""The inspection report of one scan: identification, procedure, equipment and settings,
coverage and gaps, the maps on their fixed scales, the indications, a twin view and the files
it was made from (docs/report.md)."""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from backend.ndt import SCALES, NdeProbe
from backend.reconstruction import colour_twin, load_twin

from .errors import ReportError
from .html import Section, esc, figure, kv_table, num, page, table
from .scan_files import ScanFiles, read_scan_files
from .twin_view import png_bytes, render_twin

NOT_RECORDED = '<span class="warn">not recorded</span>'
TWIN_LAYERS = ("thickness", "amplitude", "backwall", "scanned")
"""The twin view shows the first of these layers the twin has."""


@dataclass(frozen=True)
class ReportMeta:
    """What the scan directory does not say: who, what, when (from the database or the
    command line). Missing items are shown as "not recorded", never guessed."""

    part_name: str | None = None
    part_id: str | None = None
    qr_payloads: tuple[str, ...] = ()
    operator: str | None = None
    procedure: str | None = None
    scan_id: str | None = None
    job_id: str | None = None
    session_id: str | None = None
    station: str | None = None
    scanned_at: datetime | None = None
    material: str | None = None
    notes: str | None = None
    extra: dict[str, str] = field(default_factory=dict)


def _when(meta: ReportMeta, files: ScanFiles) -> str:
    if meta.scanned_at is not None:
        return esc(meta.scanned_at.astimezone(UTC).strftime("%Y-%m-%d %H:%M UTC"))
    t = datetime.fromtimestamp((files.directory / "summary.json").stat().st_mtime, UTC)
    return (
        esc(t.strftime("%Y-%m-%d %H:%M UTC")) + ' <span class="muted">(summary.json written)</span>'
    )


def _or_missing(value: str | None) -> str:
    return esc(value) if value else NOT_RECORDED


def identification(meta: ReportMeta, files: ScanFiles) -> Section:
    qr = ", ".join(esc(q) for q in meta.qr_payloads) if meta.qr_payloads else NOT_RECORDED
    rows = [
        ("Part", _or_missing(meta.part_name)),
        ("QR code", qr),
        ("Part id", _or_missing(meta.part_id)),
        ("Scan date", _when(meta, files)),
        ("Operator", _or_missing(meta.operator)),
        ("Scan id", _or_missing(meta.scan_id)),
        ("Job id", _or_missing(meta.job_id)),
    ]
    if meta.session_id:
        rows.append(("Session", esc(meta.session_id)))
    if meta.station:
        rows.append(("Station", esc(meta.station)))
    rows += [(k, esc(v)) for k, v in meta.extra.items()]
    if meta.notes:
        rows.append(("Notes", esc(meta.notes)))
    return Section("identification", "Identification", kv_table(rows))


def procedure(meta: ReportMeta, files: ScanFiles) -> Section:
    s, p = files.summary, files.probe
    rows = [
        ("Procedure", _or_missing(meta.procedure)),
        (
            "Technique",
            "pulse-echo contact UT through a conformable delay line, force-coupled raster",
        ),
        ("Pressing force", f"{num(s.get('force_mean_n'), 1)} ± {num(s.get('force_std_n'), 2)} N"),
        ("Tool normal error p95", f"{num(s.get('normal_error_deg_p95'), 2)}°"),
        ("Raster lines", num(p.get("lines"), 0)),
        ("A-scan spacing", f"{num(p.get('ascan_spacing_m'), 1, 1e3)} mm (median along a line)"),
        ("A-scans", num(s.get("n_ascans", p.get("n_ascans")), 0)),
        ("Scan time", f"{num(s.get('sim_time_s'), 1)} s"),
    ]
    return Section("procedure", "Procedure", kv_table(rows))


def _gate_rows(gates: dict[str, Any]) -> list[list[str]]:
    rows = []
    for name in ("interface", "defect", "thickness", "backwall"):
        g = gates.get(name)
        if isinstance(g, dict):
            thr = g.get("threshold")
            unit = "" if name in ("interface",) else " % FSH"
            rows.append(
                [
                    esc(name),
                    num(g.get("start_s"), 2, 1e6),
                    num(g.get("width_s"), 2, 1e6),
                    "—" if thr is None else f"{num(thr, 1)}{unit}",
                ]
            )
    return rows


def equipment(meta: ReportMeta, files: ScanFiles) -> Section:
    g, p = files.gates or {}, files.probe
    try:
        fa, fb = NdeProbe().face()
        face = f"{fa * 1e3:.0f} × {fb * 1e3:.0f} mm"
    except Exception:  # a report still prints without the tool file
        face = NOT_RECORDED
    material = g.get("material") or meta.material
    rows = [
        ("Probe", f"{num(p.get('frequency_hz'), 2, 1e-6)} MHz, face {face}"),
        (
            "Digitiser",
            f"{num(p.get('sample_rate_hz'), 0, 1e-6)} MHz, {num(p.get('n_samples'), 0)} samples",
        ),
        (
            "Delay line",
            f"{num(g.get('delay_path_m'), 1, 1e3)} mm at {num(g.get('couplant_velocity_m_s'), 0)} m/s",
        ),
        ("Material", _or_missing(material if isinstance(material, str) else None)),
        (
            "Velocity",
            f"{num(g.get('velocity_m_s'), 0)} m/s" if g.get("velocity_m_s") else NOT_RECORDED,
        ),
        (
            "Gain",
            f"{num(g.get('gain_db'), 1)} dB" if g.get("gain_db") is not None else NOT_RECORDED,
        ),
        (
            "Reference",
            f"{esc(g.get('reference'))} at {num(g.get('reference_fsh'), 0)} % FSH"
            if g.get("reference")
            else NOT_RECORDED,
        ),
    ]
    body = kv_table(rows)
    gate_rows = _gate_rows(g)
    if gate_rows:
        body += "<h3>Gates</h3>" + table(
            ["gate", "start [µs]", "width [µs]", "threshold"], gate_rows, numeric=3
        )
        body += (
            '<p class="muted">Starts are after the front-wall echo (interface gate: after the '
            "pulse). Recorded with every map; a regate remakes the maps with other gates.</p>"
        )
    else:
        body += '<p class="warn">No gates.json: this scan holds no UT gate set.</p>'
    return Section("equipment", "Equipment and settings", body)


def _holes(scanned: np.ndarray) -> tuple[int, int, list[tuple[int, int, int]]]:
    """Unscanned cells enclosed by scanned ones: (cells, components, [(cells, row, col)])."""
    import cv2

    free = (~scanned).astype(np.uint8)
    n, _, stats, centroids = cv2.connectedComponentsWithStats(free, connectivity=4)
    h, w = scanned.shape
    holes = []
    for i in range(1, n):
        x, y, bw, bh, area = stats[i]
        if x == 0 or y == 0 or x + bw == w or y + bh == h:
            continue  # reaches the grid's edge: outside the scanned area
        holes.append((int(area), int(centroids[i][1]), int(centroids[i][0])))
    holes.sort(reverse=True)
    return sum(a for a, _, _ in holes), len(holes), holes


def coverage(files: ScanFiles) -> Section:
    s = files.summary
    planned, reached = s.get("n_waypoints"), s.get("waypoints_reached")
    rows = [
        (
            "Completed",
            '<span class="ok">yes</span>' if s.get("completed") else '<span class="warn">no</span>',
        ),
        (
            "Waypoints reached in contact",
            f"{num(reached, 0)} of {num(planned, 0)} ({num(s.get('coverage_fraction'), 1, 100)} %)",
        ),
        ("Path in contact", f"{num(s.get('path_contact_fraction'), 1, 100)} %"),
    ]
    body = ""
    ref = next(
        (files.maps[k] for k in ("amplitude", "backwall", "friction") if k in files.maps), None
    )
    if ref is not None:
        cell2 = ref.cell_m**2
        scanned = ref.count > 0
        no_reading = scanned & ~np.isfinite(ref.image)
        hole_cells, n_holes, holes = _holes(scanned)
        rows += [
            ("Area under the probe", f"{scanned.sum() * cell2:.4f} m²"),
            (
                "…of it without a reading",
                f"{no_reading.sum() * cell2 * 1e4:.1f} cm² ({100 * no_reading.sum() / max(scanned.sum(), 1):.1f} %)",
            ),
            ("Gaps inside the scanned area", f"{n_holes} ({hole_cells * cell2 * 1e4:.1f} cm²)"),
        ]
        if holes:
            body_rows = [
                [
                    str(i + 1),
                    f"{a * cell2 * 1e4:.1f}",
                    f"{(c + 0.5) * ref.cell_m * 1e3:.0f}",
                    f"{(r + 0.5) * ref.cell_m * 1e3:.0f}",
                ]
                for i, (a, r, c) in enumerate(holes[:10])
            ]
            body = "<h3>Largest gaps (map grid, from its lower corner)</h3>" + table(
                ["gap", "area [cm²]", "x [mm]", "y [mm]"], body_rows, numeric=3
            )
    twin = s.get("twin")
    if isinstance(twin, dict) and "scanned_vertex_fraction" in twin:
        rows.append(
            (
                "Twin surface scanned",
                f"{num(twin.get('scanned_vertex_fraction'), 1, 100)} % of its vertices",
            )
        )
    stops = s.get("stops") or []
    stop_html = (
        table(
            ["reason", "at [s]", "message"],
            [
                [esc(x.get("reason")), num(x.get("t_s"), 1), esc(x.get("message"))]
                for x in stops
                if isinstance(x, dict)
            ],
        )
        if stops
        else '<p class="ok">No protective stop.</p>'
    )
    return Section(
        "coverage", "Coverage and gaps", kv_table(rows) + body + "<h3>Stops</h3>" + stop_html
    )


def maps(files: ScanFiles) -> Section:
    figs = []
    for kind, m in files.maps.items():
        if m.png is None:
            continue
        sc = SCALES[kind]
        lo, hi = m.display_range or (sc.vmin, sc.vmax)
        caption = f"{sc.title}: scale {lo:g}–{hi:g} {m.display_unit or sc.display_unit}, cells {m.cell_m * 1e3:g} mm"
        figs.append(figure(m.png, caption, f"{kind} map", width_px=470))
    if not figs:
        return Section("maps", "C-scans", '<p class="warn">The scan holds no map image.</p>')
    note = (
        '<p class="muted">Map frame: the best-fit plane of the contact path (x along the travel, '
        "y line to line), axes in mm; transparent cells were not under the probe, grey cells "
        "were but gave no reading.</p>"
    )
    return Section("maps", "C-scans", note + "".join(figs))


def indication_rows(doc: dict[str, Any]) -> list[list[str]]:
    rows = []
    for i in doc.get("indications", []):
        if not isinstance(i, dict):
            continue
        p = i.get("p") or [None] * 3
        size = i.get("size_m") or [None, None]
        rows.append(
            [
                esc(i.get("id")),
                esc(i.get("map")),
                ", ".join(num(c, 1, 1e3) for c in p),
                f"{num(size[0], 0, 1e3)} × {num(size[1], 0, 1e3)}",
                num(i.get("area_m2"), 1, 1e4),
                num(i.get("depth_m"), 2, 1e3),
                num(i.get("remaining_thickness_m"), 2, 1e3),
                num(i.get("amplitude_fsh"), 0),
            ]
        )
    return rows


def indications(files: ScanFiles) -> Section:
    doc = files.indications
    if doc is None:
        return Section(
            "indications",
            "Indications",
            '<p class="warn">No indications.json: the scan has no UT maps.</p>',
        )
    rows = indication_rows(doc)
    rules = doc.get("rules") or {}
    called = []
    if "thickness" in rules.get("maps", []):
        called.append(
            f"remaining wall thinner than {num(1 - float(rules.get('thinning', 0.1)), 0, 100)} % of the map's median"
        )
    if "amplitude" in rules.get("maps", []):
        called.append("defect-gate echo at or above the gate's threshold")
    rule = f"Called where {' or '.join(called) or 'no map is searched'}, over at least {num(rules.get('min_area_m2'), 1, 1e4)} cm²."
    if not rows:
        return Section(
            "indications",
            "Indications",
            f'<p class="ok">None above the thresholds.</p><p class="muted">{rule}</p>',
        )
    header = [
        "id",
        "map",
        "centre x, y, z [mm, base]",
        "size [mm]",
        "area [cm²]",
        "depth [mm]",
        "remaining [mm]",
        "amplitude [% FSH]",
    ]
    return Section(
        "indications",
        f"Indications ({len(rows)})",
        table(header, rows, numeric=4) + f'<p class="muted">{rule}</p>',
    )


def twin_view(files: ScanFiles) -> Section:
    if files.twin_ply is None:
        return Section("twin", "Digital twin", '<p class="warn">The scan has no twin.ply.</p>')
    try:
        twin = load_twin(files.twin_ply)
    except Exception as exc:  # an unreadable twin is a note, not a failed report
        return Section(
            "twin", "Digital twin", f'<p class="warn">twin.ply could not be read: {esc(exc)}</p>'
        )
    layer = next(k for k in TWIN_LAYERS if k in twin.layers)
    colour_twin(twin.mesh, twin.layers, layer)
    png = png_bytes(render_twin(twin))
    if layer == "scanned":
        scale = "green: under the probe, magenta: not scanned"
    else:
        sc = SCALES[layer]
        scale = f"{sc.title} on {sc.vmin:g}–{sc.vmax:g} {sc.display_unit} (as the maps), magenta: not scanned"
    n_v, n_f = len(twin.mesh.vertices), len(twin.mesh.faces)
    caption = f"Twin seen from the robot's side, coloured by {scale}; {n_v} vertices, {n_f} faces."
    return Section("twin", "Digital twin", figure(png, caption, "digital twin view"))


def traceability(files: ScanFiles) -> Section:
    rows = [[esc(n), f"{size:,}", f"<code>{esc(h)}</code>"] for n, size, h in files.digests]
    sign = (
        '<h3>Review</h3><table class="sign"><tr><th>Inspector</th><td></td><th>Level</th><td></td>'
        "</tr><tr><th>Signature</th><td></td><th>Date</th><td></td></tr></table>"
    )
    return Section("files", "Files and review", table(["file", "bytes", "SHA-256"], rows) + sign)


def scan_sections(files: ScanFiles, meta: ReportMeta) -> list[Section]:
    """Every section of a scan's report, in reading order."""
    return [
        identification(meta, files),
        procedure(meta, files),
        equipment(meta, files),
        coverage(files),
        maps(files),
        indications(files),
        twin_view(files),
        traceability(files),
    ]


def scan_report(
    scan_dir: str | Path,
    meta: ReportMeta | None = None,
    *,
    digests: dict[str, str] | None = None,
    now: datetime | None = None,
) -> str:
    """The report of a scan directory as one self-contained HTML page (``digests``: the
    SHA-256 of files already known, e.g. from the artifact store, not hashed again).

    Raises:
        ReportError: ``scan_dir`` is not a readable scan directory.
    """
    meta = meta or ReportMeta()
    files = read_scan_files(scan_dir, digests)
    if not files.maps and files.indications is None:
        raise ReportError(
            f"{scan_dir} holds no maps (cscan_*.npz, friction.npz): nothing to report"
        )
    made = (now or datetime.now(UTC)).strftime("%Y-%m-%d %H:%M UTC")
    title = f"Inspection report — {meta.part_name or 'unnamed part'}"
    sub = f"UT contact scan{f' {meta.scan_id}' if meta.scan_id else ''}; report made {made}"
    return page(title, sub, scan_sections(files, meta), f"hullscan inspection report, made {made}.")
