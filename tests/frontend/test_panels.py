"""A panel works against its narrow context alone: a small fake page, not the operator app."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest
import viser

from frontend.viewer._results import TwinView
from frontend.viewer._twins import TwinHistoryPanel
from frontend.viewer.errors import ViewerError

from .test_results import _twin_files
from .test_twins import _Api, _history


@pytest.fixture
def server() -> Iterator[viser.ViserServer]:
    s = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield s
    s.stop()


class _HistoryApi(_Api):
    """The calls of the *Earlier twins* panel: the part's history, then load_twin's."""

    def get_json(self, path: str, **params: Any) -> Any:
        self.calls.append(("get", f"{path}?payload={params['payload']}"))
        return _history()


@dataclass
class _Page:
    """Exactly what :class:`~frontend.viewer._context.TwinHistoryContext` names."""

    server: viser.ViserServer
    api: Any
    qr_payload: str
    statuses: list[tuple[str, bool]] = field(default_factory=list)

    def run_action(self, name: str, fn: Callable[[], None], event: Any = None) -> None:
        fn()  # inline: the test sees the result at once

    def set_status(self, text: str, *, error: bool = False) -> None:
        self.statuses.append((text, error))


def test_earlier_twins_panel_lists_and_opens_a_parts_twins(server: viser.ViserServer) -> None:
    ply, ascans = _twin_files()
    result = {"artifacts": {"twin.ply": "p1", "ascans.npz": "a1"}}
    api = _HistoryApi({"j1": {"result": result}}, {"p1": ply, "a1": ascans, "p3": ply})
    page = _Page(server, api, "HULL-7")
    shown: list[TwinView] = []
    panel = TwinHistoryPanel(page, show_twin=shown.append)
    assert panel.open_btn.disabled  # nothing listed yet

    panel.refresh()
    assert api.calls == [("get", "/api/v1/parts/by-qr/history?payload=HULL-7")]
    labels = tuple(panel.choice.options)
    assert len(labels) == 2 and labels[0].startswith("2026-12-03 11:15")  # newest first
    assert not panel.open_btn.disabled
    assert panel.md.content == "2 twins of `HULL-7`, newest first."

    panel.choice.value = labels[1]  # the one whose job still names its A-scans
    panel.open_selected()
    assert len(shown) == 1 and shown[0].ascans is not None
    np.testing.assert_array_equal(shown[0].ascans[2].shape, (3, 50))
    assert page.statuses == [("twin `aaaaaaaa1111` (12 triangles, with A-scans).", False)]

    panel.choice.value = labels[0]  # made by no job on record: the twin alone
    panel.open_selected()
    assert shown[1].ascans is None
    assert page.statuses[-1][0].endswith(", no A-scans on record).")


def test_earlier_twins_panel_says_what_is_missing(server: viser.ViserServer) -> None:
    page = _Page(server, _HistoryApi({}, {}), "")
    panel = TwinHistoryPanel(page, show_twin=lambda twin: None)
    with pytest.raises(ViewerError, match="type the part's QR payload into Part QR first"):
        panel.refresh()
    with pytest.raises(ViewerError, match="no twin chosen: press Part's twins first"):
        panel.open_selected()


# -- the Session panel ---------------------------------------------------------------------


def _pose(rz: float, t: tuple[float, float, float]) -> list[list[float]]:
    c, s = np.cos(rz), np.sin(rz)
    return [[c, -s, 0, t[0]], [s, c, 0, t[1]], [0, 0, 1, t[2]], [0, 0, 0, 1]]


class _SessionApi:
    """The calls of the *Session* panel: part by QR, its sessions, one session, jobs, a PLY."""

    def __init__(self, ply: bytes) -> None:
        self.ply = ply
        self.calls: list[str] = []
        self.T1 = _pose(0.5, (2.0, -0.3, 0.1))

    def get_json(self, path: str, **params: Any) -> Any:
        self.calls.append(path)
        if path == "/api/v1/parts/by-qr":
            return {"id": "p" * 32}
        if path == "/api/v1/sessions":
            assert params == {"part_id": "p" * 32}
            first = {"id": "a" * 32, "started_at": "2026-12-20T08:00:00", "finished_at": None}
            return {"data": [first], "count": 1}
        if path == f"/api/v1/sessions/{'a' * 32}":
            station = {"scene": "hull_section"}
            return {
                "stations": [
                    {**station, "index": 2, "sim_station": "2", "T_world_base": None},
                    {
                        **station,
                        "index": 0,
                        "sim_station": "0",
                        "T_world_base": _pose(0, (0, 0, 0)),
                    },
                    {**station, "index": 1, "sim_station": "1", "T_world_base": self.T1},
                ]
            }
        if path == "/api/v1/jobs":
            twin = {"kind": "hull_twin", "params": {"session_id": "a" * 32}}
            return {
                "data": [
                    {**twin, "state": "failed", "result": None},
                    {**twin, "state": "succeeded", "result": {"ply_digest": "h1"}},
                    {**twin, "state": "succeeded", "result": {"ply_digest": "old"}},
                ]
            }
        raise AssertionError(path)

    def artifact(self, digest: str) -> bytes:
        self.calls.append(f"artifact {digest}")
        return self.ply


@dataclass
class _CellPage(_Page):
    """What :class:`~frontend.viewer._context.SessionContext` names."""

    scene_name: str = "hull_section"
    station: int = 1


def test_session_panel_draws_stations_in_the_frame_on_screen_and_opens_the_hull_twin(
    server: viser.ViserServer,
) -> None:
    import trimesh

    from frontend.viewer._sessions import SessionPanel

    ply, _ascans = _twin_files()
    api = _SessionApi(ply)
    page = _CellPage(server, api, "HULL-7")
    shown: list[TwinView] = []
    panel = SessionPanel(page, show_twin=shown.append)
    assert panel.stations_btn.disabled and panel.twin_btn.disabled
    panel.refresh()
    assert panel.md.content == "1 session of `HULL-7`." and not panel.twin_btn.disabled

    panel.show_stations()
    assert panel.md.content == (
        "2 of 3 stations placed, drawn in the frame of hull_section station 1. "
        "Not placed yet (stitch the session): station 2 (hull_section #2)."
    )
    frames = frames_of(panel)
    # station 1 is on screen: it is the origin; station 0 sits at inv(T1)
    T1 = np.asarray(api.T1)
    np.testing.assert_allclose(frames[1].position, [0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(frames[0].position, np.linalg.inv(T1)[:3, 3], atol=1e-12)

    panel.open_hull_twin()
    assert api.calls[-1] == f"/api/v1/sessions/{'a' * 32}" and "artifact h1" in api.calls
    mesh = trimesh.load(trimesh.util.wrap_as_stream(ply), file_type="ply", process=False)
    want = trimesh.transform_points(np.asarray(mesh.vertices), np.linalg.inv(T1))
    np.testing.assert_allclose(shown[0].mesh.vertices, want, atol=1e-6)
    assert page.statuses[-1][0].endswith("in the frame of hull_section station 1.")

    page.station = 5  # a station the session does not know: its reference frame
    panel.show_stations()
    assert "drawn in the session's reference frame" in panel.md.content
    np.testing.assert_allclose(frames_of(panel)[1].position, T1[:3, 3], atol=1e-12)


def frames_of(panel: Any) -> list[Any]:
    return [h for h in panel._drawn if hasattr(h, "axes_length")]


def test_session_panel_says_what_is_missing(server: viser.ViserServer) -> None:
    from frontend.viewer._sessions import SessionPanel

    panel = SessionPanel(_CellPage(server, _SessionApi(b""), ""), show_twin=lambda t: None)
    with pytest.raises(ViewerError, match="type the part's QR payload into Part QR first"):
        panel.refresh()
    with pytest.raises(ViewerError, match="no session chosen: press Part's sessions first"):
        panel.show_stations()
