"""RFC 9457 problem documents (``application/problem+json``) for every error the API returns.

Bad input is always a 4xx with the offending field paths; only genuine faults are 500.
"""

from __future__ import annotations

import logging
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from backend.core.errors import ConflictError, HullscanError, InvalidInputError, NotFoundError

log = logging.getLogger(__name__)

PROBLEM_JSON = "application/problem+json"


def problem(
    status: int,
    title: str,
    detail: str | None = None,
    *,
    errors: list[dict[str, Any]] | None = None,
) -> JSONResponse:
    """A problem+json response."""
    body: dict[str, Any] = {"type": "about:blank", "title": title, "status": status}
    if detail:
        body["detail"] = detail
    if errors:
        body["errors"] = errors
    return JSONResponse(body, status_code=status, media_type=PROBLEM_JSON)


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
    async def _validation(_: Request, exc: RequestValidationError) -> JSONResponse:
        errors = [
            {"loc": ".".join(str(p) for p in e.get("loc", ())), "msg": e.get("msg", "")}
            for e in exc.errors()
        ]
        return problem(422, "Invalid request", "the request did not validate", errors=errors)

    @app.exception_handler(StarletteHTTPException)
    async def _http(_: Request, exc: StarletteHTTPException) -> JSONResponse:
        detail = exc.detail if isinstance(exc.detail, str) else None
        resp = problem(exc.status_code, detail or "HTTP error", detail)
        if exc.headers:
            resp.headers.update(exc.headers)
        return resp

    @app.exception_handler(HullscanError)
    async def _domain(_: Request, exc: HullscanError) -> JSONResponse:
        status = _status_for(exc)
        errors = [{"loc": exc.field, "msg": exc.message}] if exc.field else None
        return problem(status, type(exc).__name__, exc.message, errors=errors)

    @app.exception_handler(Exception)
    async def _unexpected(_: Request, exc: Exception) -> JSONResponse:
        log.exception("unhandled error")
        return problem(500, "Internal Server Error", "an unexpected error occurred")
