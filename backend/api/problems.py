"""RFC 9457 problem documents (``application/problem+json``) for every error the API returns.

Bad input is always a 4xx with the offending field paths; only genuine faults are 500. Every
problem carries the request's id (``request_id``, also the ``X-Request-ID`` header); a 500
says nothing else about the fault: its traceback goes to the server log under that id.
"""

from __future__ import annotations

import logging
from http import HTTPStatus
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from backend.api.schemas.constraints import error_message
from backend.core.errors import ConflictError, HullscanError, InvalidInputError, NotFoundError

log = logging.getLogger(__name__)

PROBLEM_JSON = "application/problem+json"
REQUEST_ID_HEADER = "X-Request-ID"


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
    headers = None
    if request_id:
        body["request_id"] = request_id
        headers = {REQUEST_ID_HEADER: request_id}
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


def install_problem_handlers(app: FastAPI) -> None:
    """Route every error through problem+json."""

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
