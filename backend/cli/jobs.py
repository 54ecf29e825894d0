"""`hullscan jobs` commands: submit, list, show, cancel and kinds, through the REST API."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Annotated, Any, NoReturn

import typer

app = typer.Typer(no_args_is_help=True, rich_markup_mode=None)

ApiOpt = Annotated[
    str | None,
    typer.Option("--api", envvar="HULLSCAN_API", help="API base URL [default from settings]."),
]
TokenOpt = Annotated[
    str | None,
    typer.Option(
        "--token",
        envvar="HULLSCAN_TOKEN",
        help="Bearer token (every call needs one when the service has users).",
    ),
]
FINAL = {"succeeded", "failed", "cancelled"}


class _Api:
    """A thin httpx client that turns transport and HTTP errors into clear CLI exits."""

    def __init__(self, api: str | None, token: str | None) -> None:
        import httpx

        if api is None:
            from backend.core.settings import get_settings

            s = get_settings()
            api = f"http://{s.api_host}:{s.api_port}"
        self.base = api.rstrip("/")
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self.client = httpx.Client(base_url=f"{self.base}/api/v1", headers=headers, timeout=30.0)

    def request(self, method: str, path: str, **kw: Any) -> Any:
        import httpx

        try:
            resp = self.client.request(method, path, **kw)
        except httpx.TransportError as exc:
            _die(f"cannot reach the hullscan API at {self.base} ({exc}); is `hullscan run` up?")
        if resp.status_code >= 400:
            _die(_problem_text(resp))
        return resp.json()

    def stream_events(self, job_id: str) -> Iterator[dict[str, Any]]:
        """Parsed SSE events of ``job_id`` until the stream ends."""
        import httpx

        try:
            with self.client.stream(
                "GET", f"/jobs/{job_id}/events", timeout=httpx.Timeout(30.0, read=None)
            ) as resp:
                if resp.status_code >= 400:
                    resp.read()
                    _die(_problem_text(resp))
                data: list[str] = []
                for line in resp.iter_lines():
                    if line.startswith("data:"):
                        data.append(line[5:].strip())
                    elif line == "" and data:
                        yield json.loads("\n".join(data))
                        data = []
        except httpx.TransportError as exc:
            _die(f"lost the event stream from {self.base} ({exc})")


def _problem_text(resp: Any) -> str:
    try:
        body = resp.json()
    except ValueError:
        return f"HTTP {resp.status_code}: {resp.text[:300]}"
    detail = body.get("detail") or body.get("title") or ""
    errors = body.get("errors") or []
    fields = ", ".join(str(e.get("loc")) for e in errors if e.get("loc"))
    return f"HTTP {resp.status_code}: {detail}" + (f" [{fields}]" if fields else "")


def _die(message: str, code: int = 2) -> NoReturn:
    typer.secho(f"error: {message}", fg=typer.colors.RED, err=True)
    raise typer.Exit(code)


def _parse_params(text: str) -> dict[str, Any]:
    if text.startswith("@"):
        path = Path(text[1:])
        try:
            text = path.read_text()
        except OSError as exc:
            _die(f"cannot read params file {path}: {exc}")
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        _die(f"--params is not valid JSON: {exc}")
    if not isinstance(value, dict):
        _die("--params must be a JSON object")
    return dict(value)


def _print_job(job: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(show_header=False, box=None)
    for key in ("id", "kind", "state", "progress", "stage", "attempts", "error", "part_id"):
        table.add_row(key, str(job.get(key)))
    for key in ("created_at", "started_at", "finished_at"):
        table.add_row(key, str(job.get(key)))
    table.add_row("params", json.dumps(job.get("params")))
    if job.get("result") is not None:
        table.add_row("result", json.dumps(job["result"]))
    if job.get("message"):
        table.add_row("message", str(job["message"]))
    Console().print(table)


def _follow(api: _Api, job: dict[str, Any]) -> dict[str, Any]:
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.percentage:>5.1f}%"),
        TextColumn("{task.fields[stage]}"),
        TimeElapsedColumn(),
    ) as bar:
        task = bar.add_task(f"{job['kind']} {job['id'][:8]}", total=1.0, stage=job["state"])
        for event in api.stream_events(job["id"]):
            kind = event.get("type")
            if kind in ("progress", "state"):
                stage = event.get("stage") or ""
                label = stage if kind == "progress" else f"{event['state']} {stage}".strip()
                bar.update(task, completed=float(event.get("progress") or 0.0), stage=label)
            if kind == "state" and event.get("state") in FINAL:
                break
    final: dict[str, Any] = api.request("GET", f"/jobs/{job['id']}")
    return final


@app.command()
def submit(
    kind: Annotated[str, typer.Argument(help="Job kind (see `hullscan jobs kinds`).")],
    params: Annotated[str, typer.Option(help="Params as JSON, or @file.json.")] = "{}",
    part_id: Annotated[str | None, typer.Option(help="Part the job concerns.")] = None,
    timeout_s: Annotated[float | None, typer.Option(help="Wall-clock limit in seconds.")] = None,
    wait: Annotated[bool, typer.Option(help="Follow progress until the job ends.")] = False,
    api: ApiOpt = None,
    token: TokenOpt = None,
) -> None:
    """Submit a job; with --wait, show a progress bar and exit non-zero unless it succeeds."""
    client = _Api(api, token)
    body: dict[str, Any] = {"kind": kind, "params": _parse_params(params)}
    if part_id is not None:
        body["part_id"] = part_id
    if timeout_s is not None:
        body["timeout_s"] = timeout_s
    job = _submit(client, body, wait=wait)
    if job is not None and job["state"] != "succeeded":
        raise typer.Exit(1)


def _submit(client: _Api, body: dict[str, Any], *, wait: bool) -> dict[str, Any] | None:
    """Submit a job: print its id, or with ``wait`` follow it and print it; the final job."""
    job: dict[str, Any] = client.request("POST", "/jobs", json=body)
    if not wait:
        typer.echo(job["id"])
        return None
    job = _follow(client, job)
    _print_job(job)
    return job


@app.command("list")
def list_(
    state: Annotated[list[str] | None, typer.Option(help="Only these states (repeatable).")] = None,
    kind: Annotated[str | None, typer.Option(help="Only this kind.")] = None,
    part_id: Annotated[str | None, typer.Option(help="Only this part.")] = None,
    limit: Annotated[int, typer.Option(min=1, max=1000)] = 50,
    offset: Annotated[int, typer.Option(min=0)] = 0,
    as_json: Annotated[bool, typer.Option("--json", help="Print the raw JSON.")] = False,
    api: ApiOpt = None,
    token: TokenOpt = None,
) -> None:
    """List jobs, newest first."""
    from rich.console import Console
    from rich.table import Table

    query: dict[str, Any] = {"limit": limit, "offset": offset}
    if state:
        query["state"] = state
    if kind:
        query["kind"] = kind
    if part_id:
        query["part_id"] = part_id
    page = _Api(api, token).request("GET", "/jobs", params=query)
    if as_json:
        typer.echo(json.dumps(page, indent=2))
        return
    table = Table("id", "kind", "state", "progress", "attempts", "created", "error")
    for j in page["data"]:
        table.add_row(
            j["id"],
            j["kind"],
            j["state"],
            f"{100 * j['progress']:.0f}%",
            str(j["attempts"]),
            j["created_at"][:19],
            (j.get("error") or "")[:60],
        )
    Console().print(table)
    typer.echo(f"{len(page['data'])} of {page['count']} job(s)")


@app.command()
def show(
    job_id: str,
    as_json: Annotated[bool, typer.Option("--json", help="Print the raw JSON.")] = False,
    api: ApiOpt = None,
    token: TokenOpt = None,
) -> None:
    """Show one job."""
    job = _Api(api, token).request("GET", f"/jobs/{job_id}")
    if as_json:
        typer.echo(json.dumps(job, indent=2))
    else:
        _print_job(job)


@app.command()
def cancel(job_id: str, api: ApiOpt = None, token: TokenOpt = None) -> None:
    """Cancel a queued job, or ask a running one to stop."""
    job = _Api(api, token).request("POST", f"/jobs/{job_id}/cancel")
    what = "cancel requested" if job["state"] == "running" else job["state"]
    typer.echo(f"{job_id}: {what}")


@app.command()
def resume(job_id: str, api: ApiOpt = None, token: TokenOpt = None) -> None:
    """Resume a robot-motion job interrupted by a worker crash, once the robot is safe."""
    job = _Api(api, token).request("POST", f"/jobs/{job_id}/resume")
    typer.echo(f"{job_id}: {job['state']} ({job['message']})")


@app.command()
def abort(job_id: str, api: ApiOpt = None, token: TokenOpt = None) -> None:
    """Abort a robot-motion job interrupted by a worker crash."""
    job = _Api(api, token).request("POST", f"/jobs/{job_id}/abort")
    typer.echo(f"{job_id}: {job['state']} ({job['error']})")


@app.command()
def kinds(api: ApiOpt = None, token: TokenOpt = None) -> None:
    """List the registered job kinds and their params."""
    page = _Api(api, token).request("GET", "/jobs/kinds")
    for k in page["data"]:
        props = k["params_schema"].get("properties", {})
        typer.echo(f"{k['name']}: {k['description']}")
        for name, spec in props.items():
            typer.echo(f"    {name} ({spec.get('type', '?')}, default {spec.get('default')!r})")
