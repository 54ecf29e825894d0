"""HTML building blocks of the report: one self-contained, printable page.

Everything the page shows is inside the file (images as ``data:`` URIs, the style sheet in
the head): it opens from a disk, a mail or the API alike, prints to PDF from any browser
(A4, each section kept whole where it fits) and runs no script. Every piece of text that
came from a file or a database row is escaped here, so a part named ``<script>`` is shown,
not run.
"""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

REPORT_CSP = (
    "default-src 'none'; img-src data:; style-src 'unsafe-inline'; base-uri 'none'; "
    "form-action 'none'; frame-ancestors 'none'"
)
"""Content-Security-Policy of a served report: its own styles and images, nothing else."""

STYLE = """
body { font: 13px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; color: #111;
  margin: 0 auto; max-width: 1000px; padding: 16px 24px; }
h1 { font-size: 22px; margin: 0 0 4px; } h2 { font-size: 16px; margin: 22px 0 6px;
  border-bottom: 2px solid #234; padding-bottom: 2px; } h3 { font-size: 14px; margin: 12px 0 4px; }
table { border-collapse: collapse; margin: 4px 0 8px; } td, th { border: 1px solid #bbb;
  padding: 2px 8px; text-align: left; vertical-align: top; } th { background: #eef2f6; }
table.kv th { width: 15em; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
figure { margin: 8px 0; display: inline-block; vertical-align: top; }
figure img { max-width: 100%; border: 1px solid #ddd; } figcaption { color: #444; font-size: 12px; }
.muted { color: #666; } .warn { color: #a40; font-weight: 600; } .ok { color: #262; }
.sign td { height: 34px; min-width: 14em; } footer { margin-top: 24px; color: #666; font-size: 11px; }
@media print { body { max-width: none; padding: 0; } section { break-inside: avoid; }
  h2 { break-after: avoid; } @page { size: A4; margin: 14mm; } }
"""


@dataclass(frozen=True)
class Section:
    """One titled part of the report, its body already HTML."""

    key: str
    title: str
    body: str


def esc(value: object) -> str:
    """Text of any value, HTML-escaped (``None`` shows as an em dash)."""
    return "—" if value is None else html.escape(str(value), quote=True)


def num(value: object, digits: int = 2, scale: float = 1.0) -> str:
    """A number × ``scale`` with ``digits`` decimals; a dash for missing or non-finite."""
    if not isinstance(value, int | float) or isinstance(value, bool):
        return "—"
    v = float(value) * scale
    return f"{v:.{digits}f}" if math.isfinite(v) else "—"


def kv_table(rows: Iterable[tuple[str, str]]) -> str:
    """A two-column table; keys are escaped, values are HTML already."""
    body = "".join(f"<tr><th>{esc(k)}</th><td>{v}</td></tr>" for k, v in rows)
    return f'<table class="kv">{body}</table>'


def table(header: Sequence[str], rows: Iterable[Sequence[str]], *, numeric: int = 0) -> str:
    """A table; cells are HTML already. The last ``numeric`` columns align right."""
    head = "".join(f"<th>{esc(h)}</th>" for h in header)
    n = len(header)
    body = "".join(
        "<tr>"
        + "".join(
            f'<td class="num">{c}</td>' if i >= n - numeric else f"<td>{c}</td>"
            for i, c in enumerate(r)
        )
        + "</tr>"
        for r in rows
    )
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def figure(png: bytes, caption: str, alt: str, *, width_px: int | None = None) -> str:
    """An embedded PNG with an (escaped) caption."""
    src = "data:image/png;base64," + base64.b64encode(png).decode("ascii")
    w = f' style="width:{int(width_px)}px"' if width_px else ""
    return (
        f'<figure><img src="{src}" alt="{esc(alt)}"{w}>'
        f"<figcaption>{esc(caption)}</figcaption></figure>"
    )


def page(title: str, subtitle: str, sections: Sequence[Section], footer: str) -> str:
    """The whole document."""
    parts = "".join(
        f'<section id="{esc(s.key)}" data-section="{esc(s.key)}"><h2>{esc(s.title)}</h2>'
        f"{s.body}</section>"
        for s in sections
    )
    return (
        '<!doctype html><html lang="en"><head><meta charset="utf-8">'
        f"<title>{esc(title)}</title>"
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<style>{STYLE}</style></head><body>"
        f'<header><h1>{esc(title)}</h1><div class="muted">{esc(subtitle)}</div></header>'
        f"{parts}<footer>{esc(footer)}</footer></body></html>"
    )
