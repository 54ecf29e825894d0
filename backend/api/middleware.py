"""ASGI middleware of the API: a request id and ``nosniff`` on every exchange, size limits on
request bodies (JSON and multipart alike).

Both are plain ASGI (no ``BaseHTTPMiddleware``), so streamed responses and the job event
streams pass through untouched.
"""

from __future__ import annotations

import re
import uuid
from collections.abc import Mapping
from typing import Any

from starlette.datastructures import Headers, MutableHeaders
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from .problems import REQUEST_ID_HEADER, SECURITY_HEADERS, problem, status_title

_CLIENT_REQUEST_ID = re.compile(r"[A-Za-z0-9._:-]{1,64}")
"""A request id a client (or a proxy in front) may choose; anything else is replaced, so
what reaches the log is never more than a short token."""

MULTIPART_PART_OVERHEAD_BYTES = 4096
"""Allowance per multipart part for its boundary line and headers (a long file name) [bytes]."""
MULTIPART_FIELD_BYTES = 64 * 1024
"""Allowance for a text field of a multipart form without a ``maxLength`` [bytes]."""


class RequestIdMiddleware:
    """Give each HTTP request an id: the client's ``X-Request-ID`` if it is a short token,
    else a new one. It is kept in ``request.state.request_id`` (problems and the server log
    carry it) and sent back in the ``X-Request-ID`` response header.

    Being the outermost middleware, it also adds :data:`~backend.api.problems.SECURITY_HEADERS`
    (``X-Content-Type-Options: nosniff``) to every response: the static pages, artifacts,
    problems and the relayed 3D page alike."""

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
                headers = MutableHeaders(scope=message)
                headers[REQUEST_ID_HEADER] = request_id
                for name, value in SECURITY_HEADERS.items():
                    headers[name] = value
            await send(message)

        await self.app(scope, receive, send_with_id)


def _schema_of(doc: Mapping[str, Any], schema: Mapping[str, Any]) -> Mapping[str, Any]:
    """``schema`` with a top-level ``$ref`` into ``#/components/schemas`` resolved."""
    ref = schema.get("$ref")
    if isinstance(ref, str) and ref.startswith("#/components/schemas/"):
        found = doc.get("components", {}).get("schemas", {}).get(ref.rsplit("/", 1)[-1], {})
        return found if isinstance(found, Mapping) else {}
    return schema


def _is_file(prop: Mapping[str, Any]) -> bool:
    return prop.get("format") == "binary" or "contentMediaType" in prop


def _field_allowance(prop: Mapping[str, Any]) -> int:
    """Bytes a text field may take: 4 per character of its ``maxLength`` (UTF-8), else
    :data:`MULTIPART_FIELD_BYTES`."""
    lengths = [p.get("maxLength") for p in (prop, *prop.get("anyOf", ())) if isinstance(p, Mapping)]
    known = [n for n in lengths if isinstance(n, int)]
    return 4 * max(known) if known else MULTIPART_FIELD_BYTES


def multipart_limits(
    doc: Mapping[str, Any], max_upload_bytes: int
) -> list[tuple[re.Pattern[str], int]]:
    """The largest multipart body each upload operation of an OpenAPI document accepts.

    An operation's limit is the sum of its parts: ``max_upload_bytes`` per file, a text
    field's ``maxLength`` (or :data:`MULTIPART_FIELD_BYTES`), and
    :data:`MULTIPART_PART_OVERHEAD_BYTES` per part for its boundary and headers.

    Returns:
        ``(path pattern, limit [bytes])`` of every operation with a ``multipart/form-data``
        body.
    """
    out: list[tuple[re.Pattern[str], int]] = []
    for path, operations in doc.get("paths", {}).items():
        for operation in operations.values():
            content = (operation.get("requestBody") or {}).get("content", {})
            if "multipart/form-data" not in content:
                continue
            schema = _schema_of(doc, content["multipart/form-data"].get("schema", {}))
            limit = MULTIPART_PART_OVERHEAD_BYTES  # the closing boundary
            for prop in schema.get("properties", {}).values():
                size = max_upload_bytes if _is_file(prop) else _field_allowance(prop)
                limit += size + MULTIPART_PART_OVERHEAD_BYTES
            parts = (re.escape(p) for p in re.split(r"\{[^}]*\}", path))
            out.append((re.compile("[^/]+".join(parts)), limit))
    return out


class BodyLimitMiddleware:
    """Refuse request bodies over their limit with a 413 problem, before they are parsed.

    A JSON (or any other non-multipart) body may have ``max_bytes``. A multipart body sent to
    an upload route may have the sum of that route's parts (:func:`multipart_limits`, from
    ``Settings.max_upload_bytes`` per file); to any other route, ``max_bytes``. A declared
    ``Content-Length`` over the limit is answered at once, without reading the body; a body
    sent without one (chunked) is counted as it arrives and refused as soon as it passes the
    limit. The routes still hold each file to ``max_upload_bytes`` while streaming it.

    Args:
        app: The application.
        max_bytes: The limit [bytes] (``Settings.max_json_body_bytes``).
    """

    def __init__(self, app: ASGIApp, *, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes
        self._multipart: tuple[int, list[tuple[re.Pattern[str], int]]] | None = None

    def _limit(self, scope: Scope, content_type: str) -> tuple[int, str]:
        """The body limit of this request [bytes] and what a 413 says about it."""
        general = (
            self.max_bytes,
            f"the request body is larger than the limit of {self.max_bytes} bytes "
            "(setting max_json_body_bytes)",
        )
        if not content_type.startswith("multipart/form-data"):
            return general
        app = scope.get("app")
        services = getattr(getattr(app, "state", None), "services", None)
        openapi = getattr(app, "openapi", None)
        if services is None or not callable(openapi):
            return general
        max_upload = int(services.settings.max_upload_bytes)
        if self._multipart is None or self._multipart[0] != max_upload:
            self._multipart = (max_upload, multipart_limits(openapi(), max_upload))
        path = scope.get("path", "")
        for pattern, limit in self._multipart[1]:
            if pattern.fullmatch(path):
                return limit, (
                    f"the upload is larger than the {limit} bytes its parts may take together "
                    f"(setting max_upload_bytes: {max_upload} per file)"
                )
        return general

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = Headers(scope=scope)
        limit, detail = self._limit(scope, headers.get("content-type", "").lower())
        declared = headers.get("content-length", "")
        if declared.isdigit() and int(declared) > limit:
            request_id = scope.get("state", {}).get("request_id")
            response = problem(413, status_title(413), detail, request_id=request_id)
            await response(scope, receive, send)
            return
        received = 0

        async def counted() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > limit:
                    # Raised inside the route's body reading: FastAPI re-raises HTTP
                    # exceptions there, and the problem handler turns it into a 413.
                    raise StarletteHTTPException(413, detail)
            return message

        await self.app(scope, counted, send)
