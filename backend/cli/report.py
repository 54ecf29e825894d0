"""`hullscan report`: a scan's or a session's inspection report as one HTML page (docs/report.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from .jobs import ApiOpt, TokenOpt, _Api, _die, _problem_text


def register(app: typer.Typer) -> None:
    """Add the ``report`` command to the root app."""
    app.command("report")(report)


def _session_page(api: str | None, token: str | None, session_id: str) -> str:
    import httpx

    client = _Api(api, token)
    try:
        resp = client.client.get(f"/sessions/{session_id}/report.html", timeout=120.0)
    except httpx.TransportError as exc:
        _die(f"cannot reach the hullscan API at {client.base} ({exc}); is `hullscan run` up?")
    if resp.status_code >= 400:
        _die(_problem_text(resp))
    return resp.text


def report(
    out: Annotated[Path, typer.Option("--out", help="The HTML file to write.")],
    scan: Annotated[
        Path | None, typer.Option("--scan", help="Scan directory (docs/scan-format.md).")
    ] = None,
    session: Annotated[
        str | None,
        typer.Option("--session", help="A stored session's id: its report from the API."),
    ] = None,
    part: Annotated[str | None, typer.Option("--part", help="Part name (with --scan).")] = None,
    qr: Annotated[
        list[str] | None, typer.Option("--qr", help="The part's QR payload (repeatable).")
    ] = None,
    operator: Annotated[str | None, typer.Option("--operator", help="Who scanned.")] = None,
    procedure: Annotated[
        str | None, typer.Option("--procedure", help="The written procedure followed.")
    ] = None,
    api: ApiOpt = None,
    token: TokenOpt = None,
) -> None:
    """Write the inspection report of a scan directory (--scan) or of a stored session
    (--session, fetched from the API): identification, procedure, probe, gain and gates,
    coverage and gaps, the maps on their scales, the indications, a twin view and the files.
    Open it in a browser; print it to PDF from there."""
    from backend.core.errors import HullscanError
    from backend.report import ReportMeta, scan_report

    if (scan is None) == (session is None):
        typer.echo("error: give exactly one of --scan DIR and --session ID", err=True)
        raise typer.Exit(code=2)
    if session is not None:
        if part or qr or operator or procedure:
            typer.echo("error: --part/--qr/--operator/--procedure go with --scan", err=True)
            raise typer.Exit(code=2)
        html = _session_page(api, token, session)
    else:
        assert scan is not None  # exactly one of the two was given
        meta = ReportMeta(
            part_name=part, qr_payloads=tuple(qr or ()), operator=operator, procedure=procedure
        )
        try:
            html = scan_report(scan, meta)
        except HullscanError as exc:
            typer.echo(f"error: {exc.message}", err=True)
            raise typer.Exit(code=2) from exc
    try:
        out.write_text(html, encoding="utf-8")
    except OSError as exc:
        typer.echo(f"error: cannot write {out}: {exc.strerror or exc}", err=True)
        raise typer.Exit(code=2) from exc
    typer.echo(f"wrote {out} ({len(html.encode()) / 1e6:.1f} MB)")
