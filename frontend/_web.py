"""The static operator pages (parts, a part's history, jobs) served by the API at ``/``.

Plain HTML and a little vanilla JavaScript in ``frontend/static/``: no build step. The pages
use only the public REST API (``/api/v1``) and its SSE event streams, like any client.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fastapi import APIRouter, FastAPI, Request
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles

STATIC_DIR = Path(__file__).parent / "static"
PAGES = {"/": "index.html", "/part": "part.html", "/jobs": "jobs.html", "/login": "login.html"}

router = APIRouter(include_in_schema=False)


def _page(filename: str) -> Any:
    def serve() -> FileResponse:
        return FileResponse(STATIC_DIR / filename, media_type="text/html")

    serve.__name__ = f"page_{filename.removesuffix('.html')}"
    return serve


for _path, _file in PAGES.items():
    router.add_api_route(_path, _page(_file), methods=["GET"])


@router.get("/ui/config.json")
def ui_config(request: Request) -> dict[str, Any]:
    """What the pages need to know: where the 3D page is (behind this service) and the API."""
    return {"viewer": "/viewer/", "api": "/api/v1"}


def mount_static(app: FastAPI) -> None:
    """Serve the pages at ``/``, ``/part?id=…``, ``/jobs`` and their assets at ``/static``.

    Routes are exact paths, so this may be called before or after the API routers.
    """
    app.include_router(router)
    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
