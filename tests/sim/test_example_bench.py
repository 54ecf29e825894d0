"""The scene viewer example starts and exits; the capture benchmark reports its numbers."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def test_show_scene_example_runs_and_exits() -> None:
    spec = importlib.util.spec_from_file_location(
        "show_scene", ROOT / "examples" / "01_cell" / "01_show_scene.py"
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.main(["--scene", "holed_plate", "--seconds", "0.5", "--port", "8799"])


@pytest.mark.slow
def test_capture_bench_reports() -> None:
    from bench import capture

    res = capture.run(repeats=1)
    assert res["width"] == 1280 and res["height"] == 720
    assert res["capture_s"] > res["raycast_s"] > 0
