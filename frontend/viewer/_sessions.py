"""The *Session* panel: a part's inspection sessions, their stations in one frame, the hull twin.

A hull is inspected from many robot stations in one session; stitching places every station's
base in the session's reference frame (``T_world_base``, docs/stitching.md) and the
``hull_twin`` job merges the stations' scan twins there. *Part's sessions* lists the sessions
of the part in *Part QR* (``GET /parts/by-qr``, ``GET /sessions?part_id=``); *Show stations*
draws each placed station's base as a labelled frame and names the ones not placed yet;
*Open hull twin* loads the session's newest hull twin into the Twin panel. Everything is drawn
in the frame of the robot on screen when its scene and station belong to the session (the
scene's origin is that robot's base), else in the session's reference frame, as the status
line says.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import viser

from backend.core.arrays import F64
from backend.core.transforms import quat_wxyz_from_matrix

from ._results import TwinView, twin_from_ply
from .errors import ViewerError

if TYPE_CHECKING:
    from ._context import SessionContext

NONE = "(none)"
"""Dropdown entry while no session is listed."""
FRAMES = "/session/stations"
"""Scene node under which the station frames are drawn."""


@dataclass(frozen=True)
class StationPlace:
    """Where a session's station stands.

    Attributes:
        index: The station's index in the session.
        label: What its frame is labelled with.
        T_world_base: Its base in the session's reference frame (4, 4) [m]; None until the
            session is stitched with a code this station sees.
        scene: The simulated scene it was taken in, if any.
        sim_station: The simulated scene's station name, if any.
    """

    index: int
    label: str
    T_world_base: F64 | None
    scene: str | None
    sim_station: str | None


def station_places(detail: dict[str, Any]) -> list[StationPlace]:
    """The stations of a session document (``GET /sessions/{id}``), in index order."""
    out = []
    for s in sorted(detail.get("stations", []), key=lambda s: int(s["index"])):
        T = s.get("T_world_base")
        sim = s.get("sim_station")
        label = f"station {s['index']}" + (f" ({s['scene']} #{sim})" if s.get("scene") else "")
        out.append(
            StationPlace(
                index=int(s["index"]),
                label=label,
                T_world_base=None if T is None else np.asarray(T, dtype=np.float64),
                scene=s.get("scene"),
                sim_station=None if sim is None else str(sim),
            )
        )
    return out


def view_from_world(places: list[StationPlace], scene: str, station: int) -> F64 | None:
    """``T_view_world`` (4, 4): the session frame seen from the robot on screen, when the
    scene and station on screen are one of the session's placed stations; else None."""
    for p in places:
        if p.T_world_base is not None and p.scene == scene and p.sim_station == str(station):
            inv: F64 = np.asarray(np.linalg.inv(p.T_world_base), dtype=np.float64)
            return inv
    return None


def newest_hull_twin(jobs: list[dict[str, Any]], session_id: str) -> dict[str, Any] | None:
    """The result of the newest succeeded ``hull_twin`` job of ``session_id`` (jobs newest
    first, as ``GET /jobs`` lists them), or None."""
    for job in jobs:
        params = job.get("params") or {}
        if (
            job.get("kind") == "hull_twin"
            and job.get("state") == "succeeded"
            and params.get("session_id") == session_id
            and (job.get("result") or {}).get("ply_digest")
        ):
            result: dict[str, Any] = job["result"]
            return result
    return None


def transformed(twin: TwinView, T: F64) -> TwinView:
    """``twin`` with its mesh (and A-scan positions) moved by ``T`` (4, 4)."""
    mesh = twin.mesh.copy()
    mesh.apply_transform(T)
    ascans = twin.ascans
    if ascans is not None:
        p = ascans[0] @ T[:3, :3].T + T[:3, 3]
        ascans = (p, ascans[1], ascans[2])
    return TwinView(mesh, twin.values, twin.units, twin.scanned, ascans)


class SessionPanel:
    """*Part's sessions* / *Session* / *Show stations* / *Open hull twin*.

    Args:
        ctx: The page: server, worker thread, API, status line, *Part QR* and the cell shown.
        show_twin: Loads a twin into the Twin panel (layers, colours, clicks).
    """

    def __init__(self, ctx: SessionContext, *, show_twin: Callable[[TwinView], None]) -> None:
        self.ctx = ctx
        self._show_twin = show_twin
        self.sessions: dict[str, str] = {}
        self._drawn: list[Any] = []
        gui = ctx.server.gui
        with gui.add_folder("Session", expand_by_default=False):
            self.list_btn = gui.add_button("Part's sessions", icon=viser.Icon.LIST)
            self.choice = gui.add_dropdown("Session", options=(NONE,))
            self.stations_btn = gui.add_button("Show stations", disabled=True)
            self.twin_btn = gui.add_button("Open hull twin", disabled=True)
            self.md = gui.add_markdown("Lists the sessions of the part in *Part QR*.")
        self.list_btn.on_click(lambda e: ctx.run_action("part's sessions", self.refresh, e))
        self.stations_btn.on_click(lambda e: ctx.run_action("stations", self.show_stations, e))
        self.twin_btn.on_click(lambda e: ctx.run_action("hull twin", self.open_hull_twin, e))

    @property
    def session_id(self) -> str:
        sid = self.sessions.get(str(self.choice.value))
        if sid is None:
            raise ViewerError("no session chosen: press Part's sessions first")
        return sid

    def refresh(self) -> None:
        """List the sessions of the part whose QR payload is in *Part QR*, newest first."""
        payload = self.ctx.qr_payload
        if not payload:
            raise ViewerError("type the part's QR payload into Part QR first")
        part = self.ctx.api.get_json("/api/v1/parts/by-qr", payload=payload)
        page = self.ctx.api.get_json("/api/v1/sessions", part_id=part["id"])
        self.sessions = {}
        for s in page["data"]:
            at = str(s.get("started_at", ""))[:16].replace("T", " ")
            state = "open" if s.get("finished_at") is None else "finished"
            self.sessions[f"{at} · {s['id'][:8]} · {state}"] = str(s["id"])
        self.choice.options = tuple(self.sessions) or (NONE,)
        found = bool(self.sessions)
        self.stations_btn.disabled = self.twin_btn.disabled = not found
        n = len(self.sessions)
        self.md.content = f"{n} session{'s' if n != 1 else ''} of `{payload}`."

    def _places(self) -> tuple[list[StationPlace], F64, str]:
        detail = self.ctx.api.get_json(f"/api/v1/sessions/{self.session_id}")
        places = station_places(detail)
        T = view_from_world(places, self.ctx.scene_name, self.ctx.station)
        if T is None:
            return places, np.eye(4), "the session's reference frame"
        return places, T, f"the frame of {self.ctx.scene_name} station {self.ctx.station}"

    def show_stations(self) -> None:
        """Draw every placed station's base as a labelled frame; name the unplaced ones."""
        places, T_view_world, frame = self._places()
        scene = self.ctx.server.scene
        for handle in self._drawn:  # the frames of an earlier choice
            handle.remove()
        self._drawn = []
        placed = [p for p in places if p.T_world_base is not None]
        for p in placed:
            assert p.T_world_base is not None
            T = T_view_world @ p.T_world_base
            name = f"{FRAMES}/{p.index}"
            self._drawn.append(
                scene.add_frame(
                    name,
                    wxyz=quat_wxyz_from_matrix(T[:3, :3]),
                    position=T[:3, 3],
                    axes_length=0.3,
                    axes_radius=0.01,
                )
            )
            self._drawn.append(scene.add_label(f"{name}/label", p.label, position=(0, 0, 0.35)))
        missing = [p.label for p in places if p.T_world_base is None]
        text = f"{len(placed)} of {len(places)} stations placed, drawn in {frame}."
        if missing:
            text += " Not placed yet (stitch the session): " + ", ".join(missing) + "."
        self.md.content = text

    def open_hull_twin(self) -> None:
        """Load the session's newest hull twin into the Twin panel."""
        sid = self.session_id
        jobs = self.ctx.api.get_json("/api/v1/jobs", kind="hull_twin", limit=1000)["data"]
        result = newest_hull_twin(jobs, sid)
        if result is None:
            raise ViewerError(f"session {sid[:8]} has no hull twin yet: run its hull_twin job")
        twin = twin_from_ply(self.ctx.api.artifact(str(result["ply_digest"])))
        _places, T_view_world, frame = self._places()
        self._show_twin(transformed(twin, T_view_world))
        self.ctx.set_status(
            f"hull twin of session `{sid[:8]}` ({len(twin.mesh.faces):,} triangles), in {frame}."
        )
