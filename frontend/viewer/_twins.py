"""Earlier twins of a part, reopened on the 3D page from the part's history (REST only).

The Twin panel shows the twin of the scan just run; an inspector also wants the twins of
earlier sessions. *Part's twins* reads ``GET /api/v1/parts/by-qr/history`` for the payload
in the *Part QR* field, lists its twins newest first, and *Open twin* loads the chosen one
the same way a finished scan's twin is loaded: ``twin.ply`` and, from the result of the
job that made it, ``ascans.npz`` (so a click still shows the A-scan there). A twin whose
job record is gone opens without A-scans.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import viser

from ._results import TwinView, fetch_twin, twin_from_ply
from .errors import ApiError, ViewerError

if TYPE_CHECKING:
    from ._client import ApiClient
    from ._context import TwinHistoryContext

NONE = "(none)"
"""Dropdown entry while no twin is listed."""


@dataclass(frozen=True)
class TwinEntry:
    """One twin of a part's history.

    Attributes:
        twin_id: Twin row id.
        label: What the dropdown shows (time, id, size).
        ply_digest: Artifact digest of ``twin.ply``.
        job_id: The job that made it (its result names ``ascans.npz``), if known.
    """

    twin_id: str
    label: str
    ply_digest: str
    job_id: str | None


def twin_entries(history: dict[str, Any]) -> list[TwinEntry]:
    """The twins of a part-history document (``GET /parts/…/history``), newest first.

    Entries without a ``ply_digest`` (nothing to show) are skipped.
    """
    out = []
    for e in history.get("data", []):
        if e.get("kind") != "twin":
            continue
        d = e.get("detail") or {}
        ply = d.get("ply_digest")
        if not ply:
            continue
        at = str(e.get("at", ""))[:16].replace("T", " ")
        faces = (d.get("metrics") or {}).get("faces")
        size = f" · {int(faces):,} triangles" if isinstance(faces, int | float) else ""
        job = d.get("job_id")
        out.append(TwinEntry(str(e["id"]), f"{at} · {e['id'][:8]}{size}", str(ply), job))
    return out[::-1]


def load_twin(api: ApiClient, entry: TwinEntry) -> TwinView:
    """The twin of ``entry`` with its A-scans when the job that made it is still on record."""
    if entry.job_id:
        try:
            job = api.job(entry.job_id)
        except ApiError as exc:
            if exc.status != 404:
                raise
            job = None  # the job record was pruned: the twin alone
        if job is not None:
            twin = fetch_twin(api, job.get("result") or {})
            if twin is not None:
                return twin
    return twin_from_ply(api.artifact(entry.ply_digest))


class TwinHistoryPanel:
    """*Part's twins* / *Earlier twin* / *Open twin* in the Twin folder.

    Args:
        ctx: The page: server, worker thread, API, status line and the *Part QR* field.
        show_twin: Loads a twin into the Twin panel (layers, colours, clicks).
    """

    def __init__(self, ctx: TwinHistoryContext, *, show_twin: Callable[[TwinView], None]) -> None:
        self.ctx = ctx
        self._show_twin = show_twin
        self.entries: dict[str, TwinEntry] = {}
        gui = ctx.server.gui
        with gui.add_folder("Earlier twins", expand_by_default=False):
            self.list_btn = gui.add_button("Part's twins", icon=viser.Icon.HISTORY)
            self.choice = gui.add_dropdown("Twin", options=(NONE,))
            self.open_btn = gui.add_button("Open twin", disabled=True)
            self.md = gui.add_markdown("Lists the twins of the part in *Part QR*.")
        self.list_btn.on_click(lambda e: ctx.run_action("part's twins", self.refresh, e))
        self.open_btn.on_click(lambda e: ctx.run_action("open twin", self.open_selected, e))

    def refresh(self) -> None:
        """List the twins of the part whose QR payload is in the *Part QR* field."""
        payload = self.ctx.qr_payload
        if not payload:
            raise ViewerError("type the part's QR payload into Part QR first")
        history = self.ctx.api.get_json("/api/v1/parts/by-qr/history", payload=payload)
        entries = twin_entries(history)
        self.entries = {e.label: e for e in entries}
        self.choice.options = tuple(self.entries) or (NONE,)
        self.open_btn.disabled = not entries
        n = len(entries)
        self.md.content = f"{n} twin{'s' if n != 1 else ''} of `{payload}`" + (
            ", newest first." if n else "."
        )

    def open_selected(self) -> None:
        """Load the chosen twin into the Twin panel (layers, colours, clicks)."""
        entry = self.entries.get(str(self.choice.value))
        if entry is None:
            raise ViewerError("no twin chosen: press Part's twins first")
        twin = load_twin(self.ctx.api, entry)
        self._show_twin(twin)
        self.ctx.set_status(
            f"twin `{entry.twin_id}` ({len(twin.mesh.faces):,} triangles"
            f"{', with A-scans' if twin.ascans is not None else ', no A-scans on record'})."
        )
