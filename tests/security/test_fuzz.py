"""Fuzzing the REST API from its OpenAPI document (schemathesis): no 5xx, and every answer is
one the document describes (status, media type, body schema).

Issue 13. Three runs, each of at least :data:`MIN_REQUESTS` requests (counted here), against
the app in process (schemathesis's ASGI transport) on SQLite, with a few rows seeded so that
some generated requests name existing parts, sessions, captures, jobs and artifacts:

- auth off (no users): every route answers;
- auth on without a credential: everything under ``/api/v1`` but login/logout is a 401;
- auth on with an operator's token.

Each operation gets valid (positive) and invalid (negative) inputs; generation is
derandomized, so a run is reproducible. A failure lists each distinct problem with a
``curl`` line that reproduces it.

Not fuzzed: ``GET /api/v1/jobs/{job_id}/events`` (Server-Sent Events of a job that, with no
workers running here, never ends: a stream, not a response to check); the WebSocket routes
(``/api/v1/jobs/{job_id}/ws``, ``/viewer/ws``) and the relayed 3D page ``/viewer/`` are not in
the OpenAPI document (tests/security/test_auth.py covers them).
"""

from __future__ import annotations

import contextlib
import hashlib
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import hypothesis.strategies as st
import pytest
import schemathesis
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis.errors import Unsatisfiable
from schemathesis import GenerationMode
from schemathesis.checks import not_a_server_error
from schemathesis.core.failures import FailureGroup
from schemathesis.python import asgi
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from backend.api import create_app
from backend.core.settings import Settings
from backend.db import crud
from backend.db.migrate import upgrade
from backend.jobs import save_capture_files
from backend.jobs import service as job_service
from tests.perception.test_capture import make_capture_files
from tests.security.test_auth import OPERATOR, auth_settings

MIN_REQUESTS = 1000
"""Requests each run must have sent."""
POSITIVE_EXAMPLES = 50
"""Valid inputs per operation (half of them with the seeded rows' ids in the path)."""
NEGATIVE_EXAMPLES = 10
"""Invalid inputs per operation."""
EXCLUDED = frozenset({"GET /api/v1/jobs/{job_id}/events"})
"""Streams, not fuzzed (see the module docstring)."""
CHECKS = [
    not_a_server_error,
    status_code_conformance,
    content_type_conformance,
    response_schema_conformance,
]


@dataclass
class Run:
    """What one run (one configuration, one credential) sent and found."""

    app: Any
    headers: dict[str, str]
    requests: int = 0
    statuses: dict[int, int] = field(default_factory=dict)
    failures: dict[str, str] = field(default_factory=dict)

    def count(self, status: int) -> None:
        self.requests += 1
        self.statuses[status] = self.statuses.get(status, 0) + 1


def _seed(app: Any) -> dict[str, str]:
    """A part with a marker, a session with a station, a capture, a stitch result, a queued
    job and an artifact; their ids by the path parameter names of the API."""
    services = app.state.services
    blob = b"fuzz artifact\n"
    info = services.store.put_bytes(blob)
    with services.session_factory() as s:
        crud.register_artifact(s, info=info, media_type="text/plain", original_name="a.txt")
        part = crud.create_part(s, name="fuzzed hull", payloads=["FUZZ-QR-1"])
        insp = crud.create_session(s, part_id=part.id, operator="fuzz")
        station = crud.create_station(s, session_id=insp.id, scene="cfrp_plate")
        f = make_capture_files()
        files = {"rgb.png": f["rgb_png"], "depth.png": f["depth_png"]}
        files["camera.json"] = f["camera_json"]
        capture = save_capture_files(
            s, services.store, files, source="upload", station_id=station.id
        )
        stitch = crud.create_stitch_result(
            s, session_id=insp.id, artifact_digest=info.digest, summary={"links": 0}
        )
        job = job_service.submit(
            s,
            kind="selftest.sleep",
            params={"seconds": 0.01},
            settings=services.settings,
        )
        s.commit()
        return {
            "part_id": part.id,
            "session_id": insp.id,
            "station_id": station.id,
            "capture_id": capture.id,
            "stitch_id": stitch.id,
            "job_id": job.id,
            "digest": hashlib.sha256(blob).hexdigest(),
        }


def _strategy(operation: Any, ids: dict[str, str], mode: GenerationMode) -> Any:
    """Cases for ``operation``: generated ones and, for valid inputs, ones naming seeded rows."""
    generated = operation.as_strategy(generation_mode=mode)
    names = [p.name for p in operation.path_parameters]
    if mode is GenerationMode.NEGATIVE or not names or not all(n in ids for n in names):
        return generated
    seeded = operation.as_strategy(path_parameters={n: ids[n] for n in names})
    return st.one_of(generated, seeded)


def _send(operation: Any, case: Any, run: Run) -> None:
    """Send ``case`` to the run's app and record what the checks say about the answer."""
    try:
        response = case.call(headers=run.headers, app=run.app)
    except Exception as exc:  # the in-process transport re-raises what gave a 500
        run.count(500)
        key = f"{operation.label}: unhandled {type(exc).__name__}"
        run.failures.setdefault(key, f"{exc}\n{case.as_curl_command(headers=run.headers)}")
        return
    run.count(response.status_code)
    try:
        case.validate_response(
            response, checks=CHECKS, headers=run.headers, transport_kwargs={"app": run.app}
        )
    except FailureGroup as group:
        for failure in group.exceptions:
            run.failures.setdefault(f"{operation.label}: {failure.title}", str(group)[:3000])


def _fuzz(operation: Any, strategy: Any, examples: int, runs: list[Run]) -> None:
    """Send up to ``examples`` cases of ``strategy``, each to every run."""

    @settings(
        max_examples=examples,
        derandomize=True,
        database=None,
        deadline=None,
        phases=[Phase.generate],
        suppress_health_check=list(HealthCheck),
    )
    @given(case=strategy)
    def send(case: Any) -> None:
        for run in runs:
            _send(operation, case, run)

    with contextlib.suppress(Unsatisfiable):  # no invalid input exists (no parameters, no body)
        send()


def _report(runs: dict[str, Run]) -> str:
    return "\n\n".join(
        f"[{who}] {key}\n{text}"
        for who, run in runs.items()
        for key, text in sorted(run.failures.items())
    )


def test_the_openapi_document_shows_every_problem_as_problem_json(tmp_path: Path) -> None:
    doc = create_app(Settings(data_dir=tmp_path), start_jobs=False).openapi()
    assert "HTTPValidationError" not in doc["components"]["schemas"]
    assert doc["components"]["schemas"]["Problem"]["required"] == ["title", "status"]
    for path, operations in doc["paths"].items():
        for method, operation in operations.items():
            responses = operation["responses"]
            for status, response in responses.items():
                if status.startswith("4"):
                    assert set(response["content"]) == {"application/problem+json"}, path
                    schema = response["content"]["application/problem+json"]["schema"]
                    assert schema == {"$ref": "#/components/schemas/Problem"}
            if path.startswith("/api/v1/") and path != "/api/v1/auth/logout":
                assert "401" in responses, (method, path)
            if operation.get("parameters") or operation.get("requestBody"):
                assert "422" in responses, (method, path)
            if operation.get("requestBody"):
                assert "413" in responses, (method, path)
            if "{" in path:
                assert "404" in responses, (method, path)
    post_parts = doc["paths"]["/api/v1/parts"]["post"]["responses"]
    assert {"401", "403", "409", "413", "422"} <= set(post_parts)


@pytest.mark.slow
def test_fuzzed_requests_get_documented_answers_and_no_5xx(tmp_path: Path) -> None:
    """Every case goes to all three runs; they share one database (so the seeded ids hold)."""
    off = Settings(data_dir=tmp_path, job_workers=1)
    on = auth_settings(tmp_path)
    upgrade(off.resolved_database_url)
    app_off, app_on = create_app(off, start_jobs=False), create_app(on, start_jobs=False)
    runs = {
        "auth-off": Run(app_off, {}),
        "anonymous": Run(app_on, {}),
        "operator": Run(app_on, {"Authorization": f"Bearer {OPERATOR}"}),
    }
    started = time.monotonic()
    schema = schemathesis.openapi.from_asgi("/openapi.json", app_off)  # starts app_off
    try:
        ids = _seed(app_off)
        for result in schema.get_all_operations():
            operation = result.ok()
            if operation.label in EXCLUDED:
                continue
            for mode, examples in (
                (GenerationMode.POSITIVE, POSITIVE_EXAMPLES),
                (GenerationMode.NEGATIVE, NEGATIVE_EXAMPLES),
            ):
                _fuzz(operation, _strategy(operation, ids, mode), examples, list(runs.values()))
    finally:
        asgi.shutdown_lifespans()
    elapsed = time.monotonic() - started
    for who, run in runs.items():
        print(f"{who}: {run.requests} requests, statuses {sorted(run.statuses.items())}")
    print(f"{sum(r.requests for r in runs.values())} requests in {elapsed:.0f} s")
    assert not any(run.failures for run in runs.values()), _report(runs)
    for who, run in runs.items():
        assert run.requests >= MIN_REQUESTS, (who, run.statuses)
        assert not any(status >= 500 for status in run.statuses), (who, run.statuses)
    anonymous = runs["anonymous"]
    assert anonymous.statuses.get(401, 0) > anonymous.requests // 2, anonymous.statuses
