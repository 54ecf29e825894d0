"""The static operator pages (parts, a part's history, jobs) served by the API at ``/``.

Plain HTML and a little vanilla JavaScript in ``frontend/static/``: no build step. The pages
use only the public REST API (``/api/v1``) and its SSE event streams, like any client.

Each page is sent with :data:`PAGE_CSP`: scripts and styles only from this origin's files (no
inline script, no ``eval``), no plugins, no framing, forms and connections to this origin.
A page's script therefore lives in ``static/<page>.js``, never in the HTML.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fastapi import APIRouter, FastAPI, Request
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles
from starlette.responses import Response

STATIC_DIR = Path(__file__).parent / "static"
PAGES = {"/": "index.html", "/part": "part.html", "/jobs": "jobs.html", "/login": "login.html"}
PAGE_CSP = "; ".join(
    (
        "default-src 'self'",
        "script-src 'self'",
        "style-src 'self'",
        "img-src 'self' data:",
        "connect-src 'self'",
        "object-src 'none'",
        "base-uri 'none'",
        "frame-ancestors 'none'",
        "form-action 'self'",
    )
)
"""The Content-Security-Policy of the static pages (not of the 3D page under ``/viewer/``,
whose viser bundle runs inline scripts)."""
PAGE_HEADERS = {"Content-Security-Policy": PAGE_CSP, "Referrer-Policy": "same-origin"}

router = APIRouter(include_in_schema=False)


def _page(filename: str) -> Any:
    def serve() -> FileResponse:
        return FileResponse(STATIC_DIR / filename, media_type="text/html", headers=PAGE_HEADERS)

    serve.__name__ = f"page_{filename.removesuffix('.html')}"
    return serve


for _path, _file in PAGES.items():
    router.add_api_route(_path, _page(_file), methods=["GET"])


@router.get("/ui/config.json")
def ui_config(request: Request) -> dict[str, Any]:
    """What the pages need to know: where the 3D page is (behind this service) and the API."""
    return {"viewer": "/viewer/", "api": "/api/v1"}


class _StaticFiles(StaticFiles):
    """The pages' assets, with the pages' headers (``/static/index.html`` is a page too)."""

    def file_response(self, *args: Any, **kwargs: Any) -> Response:
        response = super().file_response(*args, **kwargs)
        response.headers.update(PAGE_HEADERS)
        return response


def mount_static(app: FastAPI) -> None:
    """Serve the pages at ``/``, ``/part?id=…``, ``/jobs`` and their assets at ``/static``.

    Routes are exact paths, so this may be called before or after the API routers.
    """
    app.include_router(router)
    app.mount("/static", _StaticFiles(directory=STATIC_DIR), name="static")
