"""Starting and stopping the viewer next to the API (``hullscan run``)."""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import viser

    from backend.core.settings import Settings
    from backend.hardware import CellProvider

    from ._app import OperatorApp

log = logging.getLogger(__name__)


@dataclass
class ViewerHandle:
    """A running viewer.

    Attributes:
        server: The viser server.
        app: The operator page's state and GUI.
        url: Address of the page.
        api_url: Address of the API the page talks to.
    """

    server: viser.ViserServer
    app: OperatorApp
    url: str
    api_url: str

    def stop(self) -> None:
        """Stop the page's server and worker thread."""
        self.app.close()
        self.server.stop()
        self.app.api.close()


def api_base_url(settings: Settings) -> str:
    """``http://host:port`` of the API; a wildcard bind address is reached on loopback."""
    host = settings.api_host
    if host in ("0.0.0.0", "::", ""):
        host = "127.0.0.1"
    return f"http://{host}:{settings.api_port}"


def start_viewer(
    settings: Settings,
    *,
    api_url: str | None = None,
    token: str | Callable[[], str] | None = None,
    cell: CellProvider | None = None,
) -> ViewerHandle:
    """Start the 3D operator page on ``settings.viewer_host:viewer_port``; does not block.

    Browsers reach it through the API's ``/viewer`` route, which checks their login and
    Origin and passes on their operator's session; the page acts with that session. It may
    start before the API listens: it waits for ``/healthz`` in the background.

    Args:
        settings: Service settings (viewer and API addresses).
        api_url: Override of the API address.
        token: The page's own read-only credential when auth is on (a string, or a
            callable giving a fresh one per request).
        cell: The cell whose part and obstacles the scene draws (the service's own, which
            the wiring hands over); None draws none.
    """
    import viser

    from ._app import OperatorApp
    from ._client import ApiClient

    base = api_url or api_base_url(settings)
    server = viser.ViserServer(
        host=settings.viewer_host, port=settings.viewer_port, label="hullscan", verbose=False
    )
    api = ApiClient(base, token=token)
    app = OperatorApp(server, api, cell=cell)
    url = f"http://{settings.viewer_host}:{server.get_port()}"
    log.info("operator viewer at %s (API %s)", url, base)
    return ViewerHandle(server=server, app=app, url=url, api_url=base)
