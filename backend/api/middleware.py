"""ASGI middleware of the API: a request id on every exchange, a size limit on request bodies.

Both are plain ASGI (no ``BaseHTTPMiddleware``), so streamed responses and the job event
streams pass through untouched.
"""

from __future__ import annotations

import re
import uuid

from starlette.datastructures import Headers, MutableHeaders
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from .problems import REQUEST_ID_HEADER, problem, status_title

_CLIENT_REQUEST_ID = re.compile(r"[A-Za-z0-9._:-]{1,64}")
"""A request id a client (or a proxy in front) may choose; anything else is replaced, so
what reaches the log is never more than a short token."""


class RequestIdMiddleware:
    """Give each HTTP request an id: the client's ``X-Request-ID`` if it is a short token,
    else a new one. It is kept in ``request.state.request_id`` (problems and the server log
    carry it) and sent back in the ``X-Request-ID`` response header."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        given = Headers(scope=scope).get(REQUEST_ID_HEADER, "")
        request_id = given if _CLIENT_REQUEST_ID.fullmatch(given) else uuid.uuid4().hex
        scope.setdefault("state", {})["request_id"] = request_id

        async def send_with_id(message: Message) -> None:
            if message["type"] == "http.response.start":
                MutableHeaders(scope=message)[REQUEST_ID_HEADER] = request_id
            await send(message)

        await self.app(scope, receive, send_with_id)


class BodyLimitMiddleware:
    """Refuse request bodies over ``max_bytes`` with a 413 problem, before they are parsed.

    A declared ``Content-Length`` over the limit is answered at once, without reading the
    body; a body sent without one (chunked) is counted as it arrives and refused as soon as
    it passes the limit. Multipart uploads are left to the routes, which stream each file
    against ``Settings.max_upload_bytes``.

    Args:
        app: The application.
        max_bytes: The limit [bytes] (``Settings.max_json_body_bytes``).
    """

    def __init__(self, app: ASGIApp, *, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    def _detail(self) -> str:
        return (
            f"the request body is larger than the limit of {self.max_bytes} bytes "
            "(setting max_json_body_bytes)"
        )

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        headers = Headers(scope=scope) if scope["type"] == "http" else None
        content_type = headers.get("content-type", "").lower() if headers else ""
        if headers is None or content_type.startswith("multipart/form-data"):
            await self.app(scope, receive, send)
            return
        declared = headers.get("content-length", "")
        if declared.isdigit() and int(declared) > self.max_bytes:
            request_id = scope.get("state", {}).get("request_id")
            response = problem(413, status_title(413), self._detail(), request_id=request_id)
            await response(scope, receive, send)
            return
        received = 0

        async def counted() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.max_bytes:
                    # Raised inside the route's body reading: FastAPI re-raises HTTP
                    # exceptions there, and the problem handler turns it into a 413.
                    raise StarletteHTTPException(413, self._detail())
            return message

        await self.app(scope, counted, send)
