"""One real scan for the report tests: a cfrp_plate raster over a delamination and a strut."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def scan_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from backend.reconstruction import write_scan_dir
    from tests.control.conftest import run_scan

    run = run_scan("cfrp_plate", 0, center=[-0.25, 0.1, 0.0], size=(0.16, 0.12), spacing=0.01)
    return write_scan_dir(
        run.result, tmp_path_factory.mktemp("report_scan"), material="CFRP"
    ).directory
