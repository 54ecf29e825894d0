"""Credentials and roles on a live service: the REST API, the login cookie and the 3D page.

A real ``uvicorn`` serves the app with two users (an operator and a reviewer) and the viser
viewer runs behind ``/viewer``, as ``hullscan run`` starts them. What is checked:

- every read needs a credential, a reviewer cannot write, jobs record who submitted and who
  cancelled them;
- a login cookie works only from the service's own Origin for writes and for the viewer's
  WebSocket; a forged, expired or revoked session is refused;
- the 3D page cannot be opened or connected to without an operator's login; a browser
  connection relayed by the API carries its operator's session, and what the page does for
  that browser is recorded as theirs, while a connection straight to the loopback viser port
  (no session) cannot start a job.
"""

from __future__ import annotations

import asyncio
import hashlib
import time
from collections.abc import Iterator
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import httpx
import pytest
import websockets
from pydantic import SecretStr
from typer.testing import CliRunner

from backend.api.auth import SESSION_COOKIE
from backend.cli.main import app as cli
from backend.core.settings import Settings, UserEntry
from tests.browser.conftest import free_port, running_service

OPERATOR, REVIEWER = "op-token-alice-0123456789", "rv-token-rex-0123456789"
API = "/api/v1"


def _entry(name: str, role: str, token: str) -> UserEntry:
    return UserEntry(name=name, role=role, token_sha256=hashlib.sha256(token.encode()).hexdigest())  # type: ignore[arg-type]


@dataclass
class Live:
    url: str
    settings: Settings
    viewer: Any  # frontend.viewer.ViewerHandle

    def client(self, token: str | None = None, **kw: Any) -> httpx.Client:
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        return httpx.Client(base_url=self.url, headers=headers, timeout=30.0, **kw)

    @property
    def origin(self) -> str:
        return self.url


def auth_settings(data_dir: Path) -> Settings:
    """Settings of a service with the operator alice and the reviewer rex."""
    return Settings(
        data_dir=data_dir,
        api_port=free_port(),
        viewer_port=free_port(),
        job_workers=1,
        users=[_entry("alice", "operator", OPERATOR), _entry("rex", "reviewer", REVIEWER)],
        session_secret="test-secret-0123456789abcdef",  # type: ignore[arg-type]
    )


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Live]:
    settings = auth_settings(tmp_path_factory.mktemp("auth"))
    with running_service(settings) as (url, viewer):
        viewer.app.last_action.result(timeout=120)  # the page's own start-up reads
        yield Live(url, settings, viewer)


def _problem(r: httpx.Response, status: int) -> dict[str, Any]:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    body: dict[str, Any] = r.json()
    return body


# -- REST ---------------------------------------------------------------------------------

READS = ("/parts", "/jobs", "/captures", "/sessions", "/sim/scenes", "/jobs/kinds")


@pytest.mark.parametrize("path", READS)
def test_reads_need_a_credential(live: Live, path: str) -> None:
    with live.client() as anon, live.client("not-a-token") as wrong, live.client(REVIEWER) as rv:
        _problem(anon.get(API + path), 401)
        _problem(wrong.get(API + path), 401)
        assert rv.get(API + path).status_code == 200
    assert httpx.get(f"{live.url}/healthz").status_code == 200


def test_reviewers_read_operators_write_and_both_are_recorded(live: Live) -> None:
    body = {"kind": "selftest.sleep", "params": {"seconds": 30}}
    with live.client(REVIEWER) as rv, live.client(OPERATOR) as op:
        assert "operator" in _problem(rv.post(f"{API}/jobs", json=body), 403)["detail"]
        before = rv.get(f"{API}/jobs").json()["count"]
        part = op.post(f"{API}/parts", json={"name": "Severn", "markers": []})
        assert part.status_code == 201 and part.json()["created_by"] == "alice"
        job = op.post(f"{API}/jobs", json=body).json()
        assert job["created_by"] == "alice"
        _problem(rv.post(f"{API}/jobs/{job['id']}/cancel"), 403)
        cancelled = op.post(f"{API}/jobs/{job['id']}/cancel").json()
        assert cancelled["cancelled_by"] == "alice"
        assert rv.get(f"{API}/jobs").json()["count"] == before + 1
        assert rv.get(f"{API}/auth/me").json() == {
            "name": "rex",
            "role": "reviewer",
            "auth_enabled": True,
        }


def _login(live: Live, token: str) -> httpx.Client:
    c = live.client()
    r = c.post(f"{API}/auth/login", json={"token": token})
    assert r.status_code == 200, r.text
    cookie = r.headers["set-cookie"]
    assert "HttpOnly" in cookie and "SameSite=strict" in cookie.replace("Strict", "strict")
    return c


def test_login_cookie_writes_only_from_the_own_origin(live: Live) -> None:
    with live.client() as anon:
        _problem(anon.post(f"{API}/auth/login", json={"token": "guess"}), 401)
    with closing(_login(live, OPERATOR)) as c:
        assert c.get(f"{API}/parts").status_code == 200
        body = {"name": "by cookie", "markers": []}
        _problem(c.post(f"{API}/parts", json=body), 403)  # no Origin
        evil = {"Origin": "http://evil.example"}
        assert "Origin" in _problem(c.post(f"{API}/parts", json=body, headers=evil), 403)["detail"]
        r = c.post(f"{API}/parts", json=body, headers={"Origin": live.origin})
        assert r.status_code == 201 and r.json()["created_by"] == "alice"
        assert c.post(f"{API}/auth/logout").status_code == 204
        _problem(c.get(f"{API}/parts"), 401)


def test_forged_expired_and_revoked_sessions_are_refused(live: Live) -> None:
    from backend.api.auth import Principal, issue_session, principal_for_session

    settings = live.settings
    good = issue_session(settings, Principal("alice", "operator"))
    assert principal_for_session(settings, good) == Principal("alice", "operator")
    forged = issue_session(
        settings.model_copy(update={"session_secret": SecretStr("another-key-0123456789")}),
        Principal("alice", "operator"),
    )
    promoted = issue_session(settings, Principal("rex", "operator"))
    ghost = issue_session(settings, Principal("mallory", "operator"))
    with live.client() as c:
        for bad in (forged, promoted, ghost, good[:-2] + "xx"):
            _problem(c.get(f"{API}/parts", cookies={SESSION_COOKIE: bad}), 401)
            _problem(c.get(f"{API}/parts", headers={"Authorization": f"Bearer {bad}"}), 401)
        assert c.get(f"{API}/parts", cookies={SESSION_COOKIE: good}).status_code == 200
    short = settings.model_copy(update={"session_max_age_s": 1})
    old = issue_session(short, Principal("alice", "operator"))
    time.sleep(2.1)
    assert principal_for_session(short, old) is None
    revoked = settings.model_copy(update={"users": settings.users[1:]})
    assert principal_for_session(revoked, good) is None


# -- the 3D page --------------------------------------------------------------------------


def test_viewer_page_needs_an_operator_login(live: Live) -> None:
    with live.client(follow_redirects=False) as anon:
        r = anon.get("/viewer/")
        assert r.status_code == 303 and r.headers["location"].startswith("/login?next=/viewer/")
        assert "Log in" in anon.get("/login").text
    with live.client(REVIEWER) as rv:
        _problem(rv.get("/viewer/"), 403)
    with closing(_login(live, OPERATOR)) as c:
        page = c.get("/viewer/")
        assert page.status_code == 200 and "<title>Viser</title>" in page.text


def _ws_url(live: Live) -> str:
    return live.url.replace("http://", "ws://") + "/viewer"


async def _try_connect(live: Live, headers: dict[str, str]) -> str:
    """``"open"`` when the relayed viewer socket opens and sends, else why it did not."""
    import viser

    try:
        async with websockets.connect(
            _ws_url(live),
            subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
            additional_headers=headers,
            open_timeout=10,
        ) as ws:
            await asyncio.wait_for(ws.recv(), 10)
            return "open"
    except websockets.InvalidStatus as exc:
        return f"refused {exc.response.status_code}"


def _cookie_header(live: Live) -> str:
    with closing(_login(live, OPERATOR)) as c:
        return f"{SESSION_COOKIE}={c.cookies[SESSION_COOKIE]}"


def test_viewer_socket_needs_a_login_and_the_own_origin(live: Live) -> None:
    cookie = _cookie_header(live)
    own = {"Origin": live.origin}
    cases = {
        "none": {},
        "no credential, own Origin": own,
        "reviewer token": {"Authorization": f"Bearer {REVIEWER}"},
        "operator cookie, forged Origin": {"Cookie": cookie, "Origin": "http://evil.example"},
        "operator token, forged Origin": {
            "Authorization": f"Bearer {OPERATOR}",
            "Origin": "http://evil.example",
        },
    }
    for what, headers in cases.items():
        assert asyncio.run(_try_connect(live, headers)) == "refused 403", what
    assert asyncio.run(_try_connect(live, {"Cookie": cookie, **own})) == "open"
    assert asyncio.run(_try_connect(live, {"Authorization": f"Bearer {OPERATOR}"})) == "open"


def _jobs(live: Live) -> list[dict[str, Any]]:
    with live.client(REVIEWER) as rv:
        data: list[dict[str, Any]] = rv.get(f"{API}/jobs", params={"limit": 1000}).json()["data"]
    return data


async def _press_capture(live: Live, url: str, headers: dict[str, str]) -> str:
    """Open a viewer connection at ``url``, press *Capture* as that client; the status line."""
    import viser

    server = live.viewer.server
    app = live.viewer.app
    before = set(server._websock_server._live_connections)
    async with websockets.connect(
        url,
        subprotocols=[f"viser-v{viser.__version__}"],
        additional_headers=headers,  # type: ignore[list-item]
    ) as ws:
        await asyncio.wait_for(ws.recv(), 10)
        (client_id,) = set(server._websock_server._live_connections) - before
        event = SimpleNamespace(client=SimpleNamespace(client_id=client_id))
        app.run_action("capture", app._capture, event)
        await asyncio.get_running_loop().run_in_executor(
            None, lambda: app.last_action.result(timeout=600)
        )
    return str(app.status.content)


def test_what_the_page_does_is_done_as_the_browsers_operator(live: Live) -> None:
    n = len(_jobs(live))
    direct = f"ws://127.0.0.1:{live.settings.viewer_port}"
    status = asyncio.run(_press_capture(live, direct, {}))
    assert "403" in status and "operator" in status, status
    assert len(_jobs(live)) == n, "a connection around the API started a job"
    status = asyncio.run(
        _press_capture(live, _ws_url(live), {"Cookie": _cookie_header(live), "Origin": live.origin})
    )
    jobs = _jobs(live)
    assert len(jobs) == n + 1, status
    assert jobs[0]["kind"] == "sim.capture" and jobs[0]["created_by"] == "alice"


# -- hullscan run -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("args", "env", "needle"),
    [
        (["--host", "0.0.0.0"], {}, "configure users first"),
        ([], {"HULLSCAN_VIEWER_HOST": "0.0.0.0"}, "loopback"),
        (
            [],
            {"HULLSCAN_VIEWER_HOST": "0.0.0.0", "HULLSCAN_AUTH_TOKENS": '["t"]'},
            "loopback",
        ),
    ],
)
def test_run_refuses_to_expose_the_cell_without_credentials(
    tmp_path: Path, args: list[str], env: dict[str, str], needle: str
) -> None:
    res = CliRunner().invoke(cli, ["run", "--data-dir", str(tmp_path), *args], env=env)
    assert res.exit_code == 2 and needle in res.output, res.output
    assert not (tmp_path / "hullscan.db").exists()


def test_users_add_prints_a_token_its_entry_accepts(tmp_path: Path) -> None:
    import json

    from backend.api.auth import principal_for_token

    res = CliRunner().invoke(cli, ["users", "add", "ada", "--role", "reviewer", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    settings = Settings(data_dir=tmp_path, users=[UserEntry(**out["entry"])])
    assert principal_for_token(settings, out["token"]) is not None
    assert out["token"] not in json.dumps(out["entry"])
    bad = CliRunner().invoke(cli, ["users", "add", "hullscan-viewer"])
    assert bad.exit_code == 2 and "reserved" in bad.output


def test_the_cli_reads_and_writes_with_its_token(live: Live) -> None:
    from backend.cli.jobs import app as jobs_cli
    from backend.cli.session import app as session_cli

    runner = CliRunner()
    api = ["--api", live.url]
    for cli_app, args in ((jobs_cli, ["list"]), (session_cli, ["list"]), (jobs_cli, ["kinds"])):
        assert runner.invoke(cli_app, [*args, *api]).exit_code == 2
        ok = runner.invoke(cli_app, [*args, *api, "--token", REVIEWER])
        assert ok.exit_code == 0, ok.output
    denied = runner.invoke(
        jobs_cli, ["submit", "selftest.sleep", "--params", "{}", *api, "--token", REVIEWER]
    )
    assert denied.exit_code == 2 and "403" in denied.output
