"""RFC 9457 problem documents (``application/problem+json``) for every error the API returns,
and their place in the OpenAPI document.

Bad input is always a 4xx with the offending field paths; only genuine faults are 500. Every
problem carries the request's id (``request_id``, also the ``X-Request-ID`` header); a 500
says nothing else about the fault: its traceback goes to the server log under that id. A body
that cannot be read at all (JSON nested past the parser, not UTF-8, multipart that does not
parse) is a 422 naming ``body``, like any other malformed input.

The OpenAPI document lists, for every operation, the problems it can answer with, all as
``application/problem+json`` (:func:`document_problems`).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Mapping
from http import HTTPStatus
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from backend.api.schemas.constraints import error_message
from backend.api.schemas.problems import PROBLEM_JSON, Problem, problem_response
from backend.core.errors import ConflictError, HullscanError, InvalidInputError, NotFoundError

log = logging.getLogger(__name__)

REQUEST_ID_HEADER = "X-Request-ID"
SECURITY_HEADERS = {"X-Content-Type-Options": "nosniff"}
"""Headers on every response: a browser never guesses a media type other than the one sent
(an uploaded page served as ``text/plain`` stays text)."""


def problem(
    status: int,
    title: str,
    detail: str | None = None,
    *,
    errors: list[dict[str, Any]] | None = None,
    request_id: str | None = None,
) -> JSONResponse:
    """A problem+json response (with ``request_id`` as an extension member and a header)."""
    body: dict[str, Any] = {"type": "about:blank", "title": title, "status": status}
    if detail:
        body["detail"] = detail
    if errors:
        body["errors"] = errors
    headers = dict(SECURITY_HEADERS)
    if request_id:
        body["request_id"] = request_id
        headers[REQUEST_ID_HEADER] = request_id
    return JSONResponse(body, status_code=status, media_type=PROBLEM_JSON, headers=headers)


def request_id_of(request: Request) -> str | None:
    """The id :class:`backend.api.middleware.RequestIdMiddleware` gave ``request``."""
    value = getattr(request.state, "request_id", None)
    return value if isinstance(value, str) else None


def status_title(status: int) -> str:
    """The standard reason phrase of ``status`` (a problem's ``title`` for plain HTTP errors)."""
    try:
        return HTTPStatus(status).phrase
    except ValueError:
        return "HTTP error"


def _status_for(exc: HullscanError) -> int:
    from backend.storage import ArtifactTooLargeError

    if isinstance(exc, ArtifactTooLargeError):
        return 413
    if isinstance(exc, NotFoundError):
        return 404
    if isinstance(exc, ConflictError):
        return 409
    status = getattr(exc, "http_status", None)
    if isinstance(status, int):
        return status
    return 422 if isinstance(exc, InvalidInputError) else 400


def _unreadable_body(exc: StarletteHTTPException) -> str:
    """Why the body of a request could not be read, in words."""
    cause = exc.__cause__
    if isinstance(cause, RecursionError):
        return "JSON nested too deeply to parse"
    if isinstance(cause, UnicodeDecodeError):
        return "JSON that is not valid UTF-8"
    detail = exc.detail if isinstance(exc.detail, str) else ""
    if cause is not None or not detail or detail == "Bad Request":
        return "not a well-formed body of its content type"
    return detail.rstrip(".")


def install_problem_handlers(app: FastAPI) -> None:
    """Route every error through problem+json, and document the problems in OpenAPI."""
    document_problems(app)

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = [
            {"loc": ".".join(str(p) for p in e.get("loc", ())), "msg": error_message(e)}
            for e in exc.errors()
        ]
        return problem(
            422,
            "Invalid request",
            "the request did not validate",
            errors=errors,
            request_id=request_id_of(request),
        )

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        detail = exc.detail if isinstance(exc.detail, str) else None
        if exc.status_code == 400:
            # Only reading the body raises a bare 400 (FastAPI for JSON it cannot parse,
            # Starlette for multipart): malformed input, as a 422 like the rest.
            msg = _unreadable_body(exc)
            return problem(
                422,
                "Invalid request",
                f"the request body could not be read: {msg}",
                errors=[{"loc": "body", "msg": msg}],
                request_id=request_id_of(request),
            )
        resp = problem(
            exc.status_code,
            status_title(exc.status_code),
            detail,
            request_id=request_id_of(request),
        )
        if exc.headers:
            resp.headers.update(exc.headers)
        return resp

    @app.exception_handler(HullscanError)
    async def _domain(request: Request, exc: HullscanError) -> JSONResponse:
        status = _status_for(exc)
        errors = [{"loc": exc.field, "msg": exc.message}] if exc.field else None
        return problem(
            status,
            type(exc).__name__,
            exc.message,
            errors=errors,
            request_id=request_id_of(request),
        )

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
        # The client learns only that it failed and the id; the log has the rest.
        request_id = request_id_of(request)
        log.error(
            "unhandled %s in %s %s [request_id=%s]",
            type(exc).__name__,
            request.method,
            request.url.path,
            request_id,
            exc_info=exc,
        )
        return problem(
            500,
            "Internal Server Error",
            "an unexpected error occurred; quote the request id when reporting it",
            request_id=request_id,
        )


# -- the OpenAPI document -----------------------------------------------------------------------

API_PREFIX = "/api/v1/"
OPEN_PATHS = frozenset({"/api/v1/auth/login", "/api/v1/auth/logout"})
"""Routes under the API prefix that need no credential (docs/api.md, Conventions)."""
SAFE_METHODS = frozenset({"get", "head", "options"})
_OWN_PROBLEMS: dict[tuple[str, str], tuple[int, ...]] = {
    # Answered by the route itself; routes/auth.py declares no ``responses=`` (yet).
    ("post", "/api/v1/auth/login"): (401, 409),
}


def _property_names(doc: Mapping[str, Any], schema: Mapping[str, Any]) -> set[str]:
    """Names of the properties ``schema`` may have (through ``$ref``, ``anyOf``, ``oneOf``)."""
    ref = schema.get("$ref", "")
    if isinstance(ref, str) and ref.startswith("#/components/schemas/"):
        schema = doc.get("components", {}).get("schemas", {}).get(ref.rsplit("/", 1)[-1], {})
    names = set(schema.get("properties", {}))
    for key in ("anyOf", "oneOf", "allOf"):
        for option in schema.get(key, ()):
            names |= _property_names(doc, option)
    return names


def _names_a_row(doc: Mapping[str, Any], operation: Mapping[str, Any]) -> bool:
    """Whether the operation's body names a row by id (``part_id``, ``session_id`` ...)."""
    for media in (operation.get("requestBody") or {}).get("content", {}).values():
        if any(n.endswith("_id") for n in _property_names(doc, media.get("schema", {}))):
            return True
    return False


def operation_problems(
    doc: Mapping[str, Any], path: str, method: str, operation: Mapping[str, Any]
) -> set[int]:
    """The problem statuses an operation of the API can answer with.

    - 401 under ``/api/v1`` but for :data:`OPEN_PATHS` (users configured, no credential),
      and 403 for a change there (a reviewer, a cookie from another Origin);
    - 404 when the path or the body names a row (an id, a digest);
    - 409 for a change to a row the path names (a finished session, a taken index ...);
    - 413 and 422 for a body, 422 for parameters;
    - what the route declares itself (``responses=``) and :data:`_OWN_PROBLEMS`.
    """
    found = {int(s) for s in operation.get("responses", {}) if s.isdigit() and 400 <= int(s) < 500}
    params = operation.get("parameters", [])
    in_path = any(p.get("in") == "path" for p in params)
    if path.startswith(API_PREFIX) and path not in OPEN_PATHS:
        found.add(401)
        if method not in SAFE_METHODS:
            found.add(403)
    if in_path or _names_a_row(doc, operation):
        found.add(404)
    if in_path and method not in SAFE_METHODS:
        found.add(409)
    if operation.get("requestBody"):
        found |= {413, 422}
    if params:
        found.add(422)
    found.update(_OWN_PROBLEMS.get((method, path), ()))
    return found


def _add_problem_schema(doc: dict[str, Any]) -> None:
    schemas = doc.setdefault("components", {}).setdefault("schemas", {})
    schema = Problem.model_json_schema(ref_template="#/components/schemas/{model}")
    schemas.update(schema.pop("$defs", {}))
    schemas["Problem"] = schema


def _drop_unreferenced(doc: dict[str, Any], names: tuple[str, ...]) -> None:
    """Remove the schemas ``names`` (in order) that nothing in ``doc`` refers to any more."""
    schemas = doc.get("components", {}).get("schemas", {})
    for name in names:
        others = {k: v for k, v in schemas.items() if k != name}
        if f'"#/components/schemas/{name}"' not in json.dumps([doc.get("paths"), others]):
            schemas.pop(name, None)


def add_problems(doc: dict[str, Any]) -> dict[str, Any]:
    """Document, in ``doc``, every operation's problems as ``application/problem+json``
    (:func:`operation_problems`), replacing FastAPI's ``application/json`` 422."""
    for path, operations in doc.get("paths", {}).items():
        for method, operation in operations.items():
            responses = operation.setdefault("responses", {})
            for status in sorted(operation_problems(doc, path, method, operation)):
                responses[str(status)] = problem_response(status)
    _add_problem_schema(doc)
    _drop_unreferenced(doc, ("HTTPValidationError", "ValidationError"))
    return doc


def document_problems(app: FastAPI) -> None:
    """Make ``app.openapi()`` return its document with :func:`add_problems` applied."""
    build: Callable[[], dict[str, Any]] = app.openapi
    done: dict[int, dict[str, Any]] = {}

    def openapi() -> dict[str, Any]:
        doc = build()  # FastAPI caches it until routes change
        if id(doc) not in done:
            done.clear()
            done[id(doc)] = add_problems(doc)
        return done[id(doc)]

    app.openapi = openapi  # type: ignore[method-assign]
