"""``/viewer``: the 3D operator page behind the API's credential and Origin checks.

The viser server listens on loopback only (``viewer_port``); this route is its one way in
from elsewhere. Page requests and the page's WebSocket need an operator (a login cookie or
a bearer token) when auth is on, and a browser's WebSocket must come from an allowed Origin.
The upstream connection carries a session token of the operator (``X-Hullscan-Session``),
with which the page calls the API for what that browser asks: jobs are recorded as theirs.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from typing import Any

import httpx
import websockets
from fastapi import APIRouter, HTTPException, Request, WebSocket, status
from fastapi.responses import RedirectResponse, Response
from starlette.websockets import WebSocketDisconnect

from backend.api.auth import (
    Principal,
    authenticate,
    issue_session,
    origin_allowed,
)
from backend.core.settings import Settings

log = logging.getLogger(__name__)

router = APIRouter(include_in_schema=False)

SESSION_HEADER = "X-Hullscan-Session"
"""Header of the upstream WebSocket with the operator's session token."""

_FORWARDED_TYPES = ("content-type", "cache-control", "last-modified", "etag")


def _upstream(settings: Settings) -> str:
    return f"127.0.0.1:{settings.viewer_port}"


def viewer_operator(settings: Settings, conn: Request | WebSocket) -> Principal | None:
    """The operator using the page (None when auth is off).

    Raises:
        HTTPException: 401 without a valid credential, 403 for a reviewer.
    """
    if not settings.auth_enabled:
        return None
    principal = authenticate(settings, conn)
    if principal is None:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "log in to use the operator page")
    if not principal.is_operator:
        raise HTTPException(
            status.HTTP_403_FORBIDDEN,
            f"user {principal.name!r} is a reviewer: the operator page drives the cell",
        )
    return principal


@router.get("/viewer")
@router.get("/viewer/{path:path}")
async def viewer_page(request: Request, path: str = "") -> Response:
    """The page's files, fetched from the loopback viser server."""
    settings: Settings = request.app.state.services.settings
    try:
        viewer_operator(settings, request)
    except HTTPException as exc:
        if exc.status_code == status.HTTP_401_UNAUTHORIZED:
            return RedirectResponse(f"/login?next=/viewer/{path}", status.HTTP_303_SEE_OTHER)
        raise
    if request.url.path == "/viewer":
        return RedirectResponse("/viewer/", status.HTTP_307_TEMPORARY_REDIRECT)
    url = f"http://{_upstream(settings)}/{path}"
    try:
        async with httpx.AsyncClient(timeout=30.0) as client:
            up = await client.get(url, params=dict(request.query_params))
    except httpx.HTTPError as exc:
        log.warning("viewer upstream %s: %s", url, exc)
        raise HTTPException(
            status.HTTP_502_BAD_GATEWAY, "the 3D viewer is not running on this service"
        ) from None
    headers = {k: v for k, v in up.headers.items() if k.lower() in _FORWARDED_TYPES}
    return Response(up.content, status_code=up.status_code, headers=headers)


@router.websocket("/viewer")
@router.websocket("/viewer/")
async def viewer_socket(websocket: WebSocket) -> None:
    """The page's WebSocket, relayed to the loopback viser server once it is allowed."""
    settings: Settings = websocket.app.state.services.settings
    if "origin" in websocket.headers and not origin_allowed(settings, websocket):
        log.warning("viewer connection refused: Origin %s", websocket.headers["origin"])
        await websocket.close(code=status.WS_1008_POLICY_VIOLATION)
        return
    try:
        principal = viewer_operator(settings, websocket)
    except HTTPException as exc:
        log.warning("viewer connection refused: %s", exc.detail)
        await websocket.close(code=status.WS_1008_POLICY_VIOLATION)
        return
    headers = {SESSION_HEADER: issue_session(settings, principal)} if principal else {}
    protocols: list[Any] = list(websocket.scope.get("subprotocols", []))
    try:
        upstream = await websockets.connect(
            f"ws://{_upstream(settings)}",
            subprotocols=protocols or None,
            additional_headers=headers,
            max_size=None,
            compression=None,
            open_timeout=10,
        )
    except (OSError, TimeoutError, websockets.InvalidHandshake) as exc:
        log.warning("viewer upstream unreachable: %s", exc)
        await websocket.close(code=status.WS_1011_INTERNAL_ERROR)
        return
    await websocket.accept(subprotocol=upstream.subprotocol)
    await _relay(websocket, upstream)


async def _relay(websocket: WebSocket, upstream: Any) -> None:
    """Copy messages both ways until either side closes."""

    async def down() -> None:
        async for message in upstream:
            if isinstance(message, bytes):
                await websocket.send_bytes(message)
            else:
                await websocket.send_text(message)

    async def up() -> None:
        while True:
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                return
            data = message.get("bytes")
            await upstream.send(data if data is not None else message.get("text", ""))

    tasks = [asyncio.create_task(down()), asyncio.create_task(up())]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for task in tasks:
            task.cancel()
        for task in tasks:
            with contextlib.suppress(
                asyncio.CancelledError,
                WebSocketDisconnect,
                websockets.ConnectionClosed,
                RuntimeError,
            ):
                await task
        await upstream.close()
        with contextlib.suppress(RuntimeError, WebSocketDisconnect):
            await websocket.close()
