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

    def run_action(self, name: str, fn: Callable[[], None]) -> None:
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
