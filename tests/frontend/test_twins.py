"""Earlier twins of a part: listing them from its history and loading one (REST only)."""

from __future__ import annotations

from typing import Any

import pytest

from frontend.viewer._twins import TwinEntry, load_twin, twin_entries
from frontend.viewer.errors import ApiError

from .test_results import _twin_files


def _history() -> dict[str, Any]:
    twin = {"kind": "twin", "session_id": "s1", "title": "digital twin of the scan"}
    return {
        "data": [
            {"kind": "session", "id": "s1", "at": "2026-12-01T08:00:00Z", "detail": {}},
            {
                **twin,
                "id": "aaaaaaaa1111",
                "at": "2026-12-01T09:30:05Z",
                "detail": {"ply_digest": "p1", "job_id": "j1", "metrics": {"faces": 133830}},
            },
            {**twin, "id": "bbbbbbbb2222", "at": "2026-12-02T10:00:00Z", "detail": {}},
            {
                **twin,
                "id": "cccccccc3333",
                "at": "2026-12-03T11:15:00Z",
                "detail": {"ply_digest": "p3", "job_id": None, "metrics": {}},
            },
        ]
    }


def test_twin_entries_newest_first_and_only_showable_ones() -> None:
    entries = twin_entries(_history())
    assert [e.twin_id for e in entries] == ["cccccccc3333", "aaaaaaaa1111"]  # b has no PLY
    assert entries[1] == TwinEntry(
        "aaaaaaaa1111", "2026-12-01 09:30 · aaaaaaaa · 133,830 triangles", "p1", "j1"
    )
    assert entries[0].label == "2026-12-03 11:15 · cccccccc" and entries[0].job_id is None
    assert twin_entries({"data": []}) == []


class _Api:
    """The two REST calls load_twin makes, served from memory."""

    def __init__(self, jobs: dict[str, Any], artifacts: dict[str, bytes]) -> None:
        self.jobs, self.artifacts = jobs, artifacts
        self.calls: list[tuple[str, str]] = []

    def job(self, job_id: str) -> dict[str, Any]:
        self.calls.append(("job", job_id))
        if job_id not in self.jobs:
            raise ApiError(f"job {job_id!r} not found", status=404)
        if self.jobs[job_id] is None:
            raise ApiError("the API does not answer", status=None)
        return dict(self.jobs[job_id])

    def artifact(self, digest: str) -> bytes:
        self.calls.append(("artifact", digest))
        return self.artifacts[digest]


def test_load_twin_takes_the_a_scans_from_the_job_that_made_it() -> None:
    ply, ascans = _twin_files()
    result = {"artifacts": {"twin.ply": "p1", "ascans.npz": "a1"}}
    api = _Api({"j1": {"result": result}}, {"p1": ply, "a1": ascans})
    twin = load_twin(api, TwinEntry("t", "t", "p1", "j1"))  # type: ignore[arg-type]
    assert twin.ascans is not None and twin.ascans[2].shape == (3, 50)
    assert set(twin.layers) == {"amplitude", "friction"}
    # A pruned job record: the twin alone, from its own PLY digest.
    api = _Api({}, {"p1": ply})
    twin = load_twin(api, TwinEntry("t", "t", "p1", "j1"))  # type: ignore[arg-type]
    assert twin.ascans is None and len(twin.mesh.faces) == 12
    assert api.calls == [("job", "j1"), ("artifact", "p1")]
    # An unreachable API is an error, not a silently poorer twin.
    with pytest.raises(ApiError, match="does not answer"):
        load_twin(_Api({"j1": None}, {"p1": ply}), TwinEntry("t", "t", "p1", "j1"))  # type: ignore[arg-type]
