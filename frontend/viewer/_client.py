"""The viewer's only way to act and fetch data: the hullscan REST API and its event stream.

Everything the 3D page does goes through :class:`ApiClient`, so an operator on another
machine has exactly what a local one has.
"""

from __future__ import annotations

import io
import json
import threading
import time
import zipfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import httpx

from backend.perception import Capture, parse_capture

from .errors import ApiError

Event = dict[str, Any]
FINAL_STATES = frozenset({"succeeded", "failed", "cancelled"})


@dataclass(frozen=True)
class JobOutcome:
    """How a followed job ended.

    Attributes:
        job_id: The job.
        state: Final state (``succeeded``, ``failed``, ``cancelled``) or ``lost`` when the
            stream broke before a final state arrived.
        result: The job's JSON result (``None`` unless it succeeded).
        error: Error text of a failed job.
    """

    job_id: str
    state: str
    result: dict[str, Any] | None
    error: str | None


class ApiClient:
    """Small synchronous client of ``/api/v1`` (thread-safe: httpx clients are).

    Args:
        base_url: ``http://host:port`` of the API.
        token: Bearer token of the page's own reads (its start-up, shared views), if the
            service requires one, or a callable giving a fresh one for each request.
            What a browser asks for goes with that browser's
            operator's credential instead (:meth:`acting_as`).
        timeout_s: Per-request timeout [s] (event streams have no read timeout).
    """

    def __init__(
        self,
        base_url: str,
        *,
        token: str | Callable[[], str] | None = None,
        timeout_s: float = 30.0,
    ):
        self.base_url = base_url.rstrip("/")
        self._token = token
        self._http = httpx.Client(base_url=self.base_url, timeout=timeout_s)
        self._lock = threading.Lock()
        self._acting = threading.local()

    def close(self) -> None:
        self._http.close()

    @contextmanager
    def acting_as(self, token: str | None) -> Iterator[None]:
        """Within the block, this thread's requests carry ``token`` (an operator's session).

        ``None`` keeps the page's own token: when auth is on, that one only reads.
        """
        before = getattr(self._acting, "token", None)
        self._acting.token = token
        try:
            yield
        finally:
            self._acting.token = before

    def _auth(self) -> dict[str, str]:
        token = getattr(self._acting, "token", None) or self._token
        if callable(token):
            token = token()
        return {"Authorization": f"Bearer {token}"} if token else {}

    def _request(self, method: str, path: str, **kwargs: Any) -> httpx.Response:
        try:
            r = self._http.request(method, path, headers=self._auth(), **kwargs)
        except httpx.HTTPError as exc:
            raise ApiError(
                f"{method} {path}: cannot reach the API at {self.base_url}: {exc}"
            ) from exc
        if r.status_code >= 400:
            detail: Any = r.text
            try:
                body = r.json()
                detail = body.get("detail", body) if isinstance(body, dict) else body
            except ValueError:
                pass
            raise ApiError(f"{method} {path} -> {r.status_code}: {detail}", status=r.status_code)
        return r

    def get_json(self, path: str, **params: Any) -> Any:
        """``GET path`` decoded as JSON (``params`` become the query string)."""
        return self._request(
            "GET", path, params={k: v for k, v in params.items() if v is not None}
        ).json()

    def post_json(self, path: str, body: dict[str, Any]) -> Any:
        """``POST path`` with a JSON body, decoded as JSON."""
        return self._request("POST", path, json=body).json()

    def get_bytes(self, path: str) -> bytes:
        return self._request("GET", path).content

    def wait_ready(self, timeout_s: float = 30.0) -> bool:
        """Poll ``/healthz`` until the API answers; False after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                if self._http.get("/healthz", timeout=2.0).status_code == 200:
                    return True
            except httpx.HTTPError:
                pass
            time.sleep(0.25)
        return False

    # Resources -------------------------------------------------------------------------

    def scenes(self) -> list[dict[str, Any]]:
        """Built-in simulated scenes: ``[{name, part, stations}]``."""
        return list(self.get_json("/api/v1/sim/scenes")["data"])

    def job_kinds(self) -> set[str]:
        return {k["name"] for k in self.get_json("/api/v1/jobs/kinds")["data"]}

    def submit_job(self, kind: str, params: dict[str, Any], *, part_id: str | None = None) -> str:
        """``POST /jobs``; returns the job id."""
        body: dict[str, Any] = {"kind": kind, "params": params}
        if part_id:
            body["part_id"] = part_id
        return str(self.post_json("/api/v1/jobs", body)["id"])

    def simulate_capture(
        self, *, scene: str, station: int, seed: int = 0, part_id: str | None = None
    ) -> str:
        """``POST /captures/simulate``; returns the ``sim.capture`` job id."""
        body: dict[str, Any] = {"scene": scene, "station": station, "seed": seed}
        if part_id:
            body["part_id"] = part_id
        return str(self.post_json("/api/v1/captures/simulate", body)["job_id"])

    def job(self, job_id: str) -> dict[str, Any]:
        return dict(self.get_json(f"/api/v1/jobs/{job_id}"))

    def cancel_job(self, job_id: str) -> None:
        self._request("POST", f"/api/v1/jobs/{job_id}/cancel")

    def capture(self, capture_id: str) -> Capture:
        """The capture's files (``files.zip``) decoded and validated."""
        data = self.get_bytes(f"/api/v1/captures/{capture_id}/files.zip")
        with zipfile.ZipFile(io.BytesIO(data)) as zf:
            return parse_capture(
                rgb_png=zf.read("rgb.png"),
                depth_png=zf.read("depth.png"),
                camera_json=zf.read("camera.json"),
            )

    def artifact(self, digest: str) -> bytes:
        return self.get_bytes(f"/api/v1/artifacts/{digest}")

    # Events ----------------------------------------------------------------------------

    def iter_events(self, job_id: str) -> Iterator[Event]:
        """The job's events from ``GET /jobs/{id}/events`` (SSE) until its final state."""
        timeout = httpx.Timeout(10.0, read=None)
        try:
            with self._http.stream(
                "GET", f"/api/v1/jobs/{job_id}/events", timeout=timeout, headers=self._auth()
            ) as r:
                if r.status_code >= 400:
                    r.read()
                    raise ApiError(
                        f"GET /jobs/{job_id}/events -> {r.status_code}: {r.text}",
                        status=r.status_code,
                    )
                for line in r.iter_lines():
                    if line.startswith("data:"):
                        yield json.loads(line[5:].strip())
        except httpx.HTTPError as exc:
            raise ApiError(f"event stream of job {job_id} broke: {exc}") from exc

    def follow(self, job_id: str, on_event: Callable[[Event], None] | None = None) -> JobOutcome:
        """Follow a job's events to its end, calling ``on_event`` for each one."""
        last: Event | None = None
        try:
            for event in self.iter_events(job_id):
                if on_event is not None:
                    on_event(event)
                if event.get("type") == "state":
                    last = event
                    if event.get("state") in FINAL_STATES:
                        break
        except ApiError:
            last = None
        if last is None or last.get("state") not in FINAL_STATES:
            # The stream broke (API restarted?): the row still says how the job ended.
            job = self.job(job_id)
            if job["state"] not in FINAL_STATES:
                return JobOutcome(job_id, "lost", None, "event stream ended early")
            return JobOutcome(job_id, job["state"], job.get("result"), job.get("error"))
        return JobOutcome(job_id, str(last["state"]), last.get("result"), last.get("error"))
