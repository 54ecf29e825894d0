"""`hullscan session` commands: an inspection session's stations, captures and stitch, via REST.

The HTTP client, the error printing, the exit codes (2 for a refused request or an unreachable
API, 1 for a job that did not succeed) and the job following are those of ``hullscan jobs``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any, Literal

import typer

from .jobs import ApiOpt, TokenOpt, _Api, _die, _problem_text, _submit

app = typer.Typer(no_args_is_help=True, rich_markup_mode=None)

CAPTURE_FILES = {
    "rgb": ("rgb.png", "image/png"),
    "depth": ("depth.png", "image/png"),
    "camera": ("camera.json", "application/json"),
}
"""Multipart field of ``POST /captures`` → (file in a capture folder, media type)."""

SessionArg = Annotated[str, typer.Argument(help="The session's id.")]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print the raw JSON.")]


def _latest_stitch(api: _Api, session_id: str) -> dict[str, Any] | None:
    """The session's newest stitch result, or None while it has not been stitched (a 404)."""
    import httpx

    # `_Api.request` exits on every 4xx; here a 404 is an answer, not an error.
    try:
        resp = api.client.get(f"/sessions/{session_id}/stitch")
    except httpx.TransportError as exc:
        _die(f"cannot reach the hullscan API at {api.base} ({exc}); is `hullscan run` up?")
    if resp.status_code == 404:
        return None
    if resp.status_code >= 400:
        _die(_problem_text(resp))
    result: dict[str, Any] = resp.json()
    return result


def _time(stamp: str | None) -> str:
    """``2026-12-22T12:25:02.394Z`` → ``2026-12-22 12:25:02`` (UTC); "" for None."""
    return "" if stamp is None else stamp[:19].replace("T", " ")


def _matrix_lines(T: list[list[float]], indent: str) -> list[str]:
    return [indent + "[" + " ".join(f"{v:10.6f}" for v in row) + " ]" for row in T]


def _stitch_lines(stitch: dict[str, Any] | None) -> list[str]:
    if stitch is None:
        return ["stitch: not stitched yet"]
    s = stitch.get("summary") or {}
    lines = [
        f"stitch: {stitch['id']} (job {stitch.get('job_id')}, {_time(stitch['created_at'])})",
        f"  reference station {s.get('reference')}, {s.get('n_placed')} station(s) placed, "
        f"{s.get('n_links')} link(s), method {s.get('method')}, optimiser {s.get('optimiser')}",
    ]
    lines += [f"  unlinked: stations {', '.join(map(str, u))}" for u in s.get("unlinked") or []]
    lines.append(f"  stitch.json: artifact {stitch['artifact_digest']}")
    return lines


def _show_lines(detail: dict[str, Any], stitch: dict[str, Any] | None) -> list[str]:
    lines = [
        f"session {detail['id']}",
        f"  part      {detail.get('part_id') or '-'}",
        f"  operator  {detail.get('operator') or '-'}",
        f"  started   {_time(detail['started_at'])}",
        f"  finished  {_time(detail.get('finished_at')) or 'no (open)'}",
    ]
    if detail.get("notes"):
        lines.append(f"  notes     {detail['notes']}")
    stations = detail.get("stations") or []
    lines.append(f"stations ({len(stations)}):")
    for st in stations:
        where = ", ".join(
            f"{key} {st[key]}" for key in ("scene", "sim_station") if st.get(key) is not None
        )
        lines.append(f"  #{st['index']}  {st['id']}" + (f"  ({where})" if where else ""))
        T = st.get("T_world_base")
        if T is None:
            lines.append("      T_world_base: not placed yet")
        else:
            lines.append("      T_world_base [m]:")
            lines += _matrix_lines(T, "        ")
    return lines + _stitch_lines(stitch)


@app.command()
def create(
    part_id: Annotated[
        str | None, typer.Option(help="The part inspected (may be set later).")
    ] = None,
    operator: Annotated[str | None, typer.Option(help="Who inspects.")] = None,
    notes: Annotated[str | None, typer.Option(help="Free text.")] = None,
    api: ApiOpt = None,
    token: TokenOpt = None,
) -> None:
    """Start an inspection session; prints its id."""
    body = {"part_id": part_id, "operator": operator, "notes": notes}
    row = _Api(api, token).request(
        "POST", "/sessions", json={k: v for k, v in body.items() if v is not None}
    )
    typer.echo(row["id"])


@app.command("list")
def list_(
    part_id: Annotated[str | None, typer.Option(help="Only this part's sessions.")] = None,
    limit: Annotated[int, typer.Option(min=1, max=1000)] = 50,
    offset: Annotated[int, typer.Option(min=0)] = 0,
    as_json: JsonOpt = False,
    api: ApiOpt = None,
    token: TokenOpt = None,
) -> None:
    """List sessions, newest first."""
    query: dict[str, Any] = {"limit": limit, "offset": offset}
    if part_id:
        query["part_id"] = part_id
    page = _Api(api, token).request("GET", "/sessions", params=query)
    if as_json:
        typer.echo(json.dumps(page, indent=2))
        return
    # Plain columns rather than a rich table: at 80 columns a table cuts the 32-character ids
    # that the other commands take.
    row = "{:32}  {:19}  {:19}  {:12}  {:32}  {}"
    typer.echo(row.format("id", "started", "finished", "operator", "part", "notes"))
    for s in page["data"]:
        typer.echo(
            row.format(
                s["id"],
                _time(s["started_at"]),
                _time(s.get("finished_at")) or "open",
                s.get("operator") or "-",
                s.get("part_id") or "-",
                (s.get("notes") or "").replace("\n", " ")[:40],
            ).rstrip()
        )
    typer.echo(f"{len(page['data'])} of {page['count']} session(s)")


@app.command()
def show(
    session_id: SessionArg, as_json: JsonOpt = False, api: ApiOpt = None, token: TokenOpt = None
) -> None:
    """Show a session, its stations' poses and its latest stitch."""
    client = _Api(api, token)
    detail = client.request("GET", f"/sessions/{session_id}")
    stitch = _latest_stitch(client, session_id)
    if as_json:
        typer.echo(json.dumps({**detail, "stitch": stitch}, indent=2))
        return
    for line in _show_lines(detail, stitch):
        typer.echo(line)


@app.command("add-station")
def add_station(
    session_id: SessionArg,
    index: Annotated[
        int | None, typer.Option(min=0, help="0-based position [default: one past the last].")
    ] = None,
    scene: Annotated[str | None, typer.Option(help="Simulator scene of the station.")] = None,
    sim_station: Annotated[
        str | None, typer.Option(help="The scene's name for this base placement.")
    ] = None,
    api: ApiOpt = None,
    token: TokenOpt = None,
) -> None:
    """Add a robot base station; prints its id."""
    body = {"index": index, "scene": scene, "sim_station": sim_station}
    row = _Api(api, token).request(
        "POST",
        f"/sessions/{session_id}/stations",
        json={k: v for k, v in body.items() if v is not None},
    )
    typer.echo(row["id"])


@app.command("add-capture")
def add_capture(
    session_id: SessionArg,
    station: Annotated[str, typer.Option("--station", help="Station id it was taken from.")],
    capture: Annotated[
        Path, typer.Option("--capture", help="Capture folder: rgb.png, depth.png, camera.json.")
    ],
    api: ApiOpt = None,
    token: TokenOpt = None,
) -> None:
    """Upload a capture folder taken from a station; prints its id."""
    files: dict[str, tuple[str, bytes, str]] = {}
    for field, (name, media) in CAPTURE_FILES.items():
        path = capture / name
        try:
            files[field] = (name, path.read_bytes(), media)
        except OSError as exc:
            _die(
                f"cannot read {path} ({exc.strerror or exc}); a capture folder holds "
                + ", ".join(n for n, _ in CAPTURE_FILES.values())
            )
    row = _Api(api, token).request(
        "POST", "/captures", files=files, data={"session_id": session_id, "station_id": station}
    )
    codes = [m["payload"] for m in row.get("markers") or []]
    read = f"{len(codes)} code(s) read" + (f": {', '.join(codes)}" if codes else "")
    typer.echo(f"capture {row['id']}: {read}", err=True)
    typer.echo(row["id"])


@app.command()
def stitch(
    session_id: SessionArg,
    code_size: Annotated[
        float,
        typer.Option(
            "--code-size", help="Side of the codes' module grid [m] (hull_section: 0.1212)."
        ),
    ],
    method: Annotated[
        Literal["best", "plane", "pnp", "thesis"],
        typer.Option(help="Link estimator (best = plane)."),
    ] = "best",
    pose_graph: Annotated[
        bool, typer.Option(help="Refine the spanning tree by the pose graph.")
    ] = True,
    wait: Annotated[bool, typer.Option(help="Follow progress until the job ends.")] = False,
    api: ApiOpt = None,
    token: TokenOpt = None,
) -> None:
    """Stitch the stations by their shared codes (a job).

    Prints the job's id; with --wait, follows the job, prints its result and exits 1
    unless it succeeds.
    """
    client = _Api(api, token)
    # An unknown session is refused here (404) rather than by a failed job.
    detail = client.request("GET", f"/sessions/{session_id}")
    params = {
        "session_id": session_id,
        "code_size_m": code_size,
        "method": method,
        "pose_graph": pose_graph,
    }
    body: dict[str, Any] = {"kind": "stitch", "params": params}
    if detail.get("part_id"):
        body["part_id"] = detail["part_id"]
    job = _submit(client, body, wait=wait)
    if job is None:
        return
    if job["state"] != "succeeded":
        _die(f"stitch job {job['id']} {job['state']}: {job.get('error') or 'no error given'}", 1)
    # The job's own stitch result, not the session's latest: another stitch may have followed.
    row = client.request("GET", f"/stitch-results/{job['result']['stitch_id']}")
    for line in _stitch_lines(row):
        typer.echo(line)


@app.command()
def finish(session_id: SessionArg, api: ApiOpt = None, token: TokenOpt = None) -> None:
    """Mark the session finished (now)."""
    row = _Api(api, token).request("POST", f"/sessions/{session_id}/finish")
    typer.echo(f"{row['id']}: finished at {_time(row['finished_at'])}")
