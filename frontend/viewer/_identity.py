"""Which operator a browser of the page is: the session the API's ``/viewer`` route passed on.

The API relays every browser's WebSocket to this loopback viser server with the operator's
session token in the ``X-Hullscan-Session`` header (``backend.api.routes.viewer``). What a
browser asks for is done with that token, so the API records the job as that operator's,
and a connection that did not come through the API (no header) can only read.

viser 1.x keeps each client's ``websockets`` connection, whose handshake request has the
headers, in its server's connection table; this is the one place that reads it.
"""

from __future__ import annotations

from typing import Any

SESSION_HEADER = "X-Hullscan-Session"


def client_session(server: Any, client: Any) -> str | None:
    """The operator session of the browser ``client`` (a viser ``ClientHandle``), if any."""
    if client is None:
        return None
    try:
        connections = server._websock_server._live_connections
        request = connections[client.client_id].request
    except (AttributeError, KeyError):
        return None
    if request is None:
        return None
    value = request.headers.get(SESSION_HEADER)
    return str(value) if value else None


def event_session(server: Any, event: Any) -> str | None:
    """The operator session of the browser that raised a GUI or scene ``event``."""
    return client_session(server, getattr(event, "client", None))
