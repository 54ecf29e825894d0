"""Generated cases on disk: a stored case reads back as the same case (sim.case_store)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sim import case_store
from sim.case_store import fingerprint, load_case, save_case
from sim.scenegen import suite_case


class FreeChecker:
    def env_collides(self, q: Any, **kw: Any) -> np.ndarray:
        return np.zeros(len(np.asarray(q).reshape(-1, 6)), dtype=bool)

    def self_collides(self, q: Any, **kw: Any) -> np.ndarray:
        return np.zeros(len(np.asarray(q).reshape(-1, 6)), dtype=bool)


def test_a_stored_case_reads_back_as_the_same_case(tmp_path: Path) -> None:
    case = suite_case(2, 0, checker=lambda w, k: FreeChecker(), target_points=300)
    save_case(case, tmp_path / "c")
    back = load_case(tmp_path / "c", checker=lambda w, k: FreeChecker())
    assert back.name == case.name and back.rejected == case.rejected
    assert back.scene.model_dump(exclude={"source_dir"}) == case.scene.model_dump(
        exclude={"source_dir"}
    )
    assert [p.tolist() for p in back.roi.polygons] == [p.tolist() for p in case.roi.polygons]
    assert back.region.info() == case.region.info()
    for f in ("points", "normals", "pixels", "depth_missing", "reachable"):
        assert np.array_equal(getattr(back.truth, f), getattr(case.truth, f)), f
    assert np.array_equal(back.truth.q_reach, case.truth.q_reach, equal_nan=True)
    assert back.truth.summary() == case.truth.summary()
    np.testing.assert_array_equal(back.capture.joint_positions, case.capture.joint_positions)
    np.testing.assert_array_equal(back.capture.T_base_camera, case.capture.T_base_camera)
    # the planner reads the depth in 0.1 mm units either way
    a, b = case.backend_capture(), back.backend_capture()
    np.testing.assert_array_equal(a.depth_m, b.depth_m)
    np.testing.assert_array_equal(a.rgb, b.rgb)
    assert back.draw["kind"] == case.draw["kind"]


def test_fingerprint_follows_the_sources(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "sim").mkdir()
    f = tmp_path / "sim" / "a.py"
    f.write_text("x = 1\n")
    monkeypatch.setattr(case_store, "ROOT", tmp_path)
    monkeypatch.setattr(case_store, "SOURCES", ("sim",))
    h = fingerprint()
    assert fingerprint() == h
    f.write_text("x = 2\n")
    assert fingerprint() != h
