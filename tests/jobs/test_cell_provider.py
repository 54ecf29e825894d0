"""The cell boundary: ``HULLSCAN_CELL`` picks the provider, ``ur`` is refused at start-up, and
the job kinds drive the cell they are handed (a recording cell stands in for the simulator)."""

from __future__ import annotations

import io
import json
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image
from pydantic import ValidationError
from sqlalchemy.orm import Session, sessionmaker
from typer.testing import CliRunner

import backend.jobs.kinds_csfa
import backend.jobs.kinds_sim  # noqa: F401  (registers the kinds)
from backend.api import create_app
from backend.cli.main import app as cli_app
from backend.core.settings import Settings, get_settings
from backend.db.models import Job, JobState
from backend.hardware import CellProvider, CellUnavailableError, SceneInfo
from backend.jobs import InvalidJobParamsError, JobContext, JobError, get_kind, lifecycle, submit
from backend.jobs.capture_io import load_capture
from backend.jobs.context import install_cell
from backend.jobs.runner import run_claimed
from backend.jobs.worker import open_cell, worker_services
from backend.storage import ArtifactStore
from sim.provider import SimCellProvider

from ..control.test_scan_job import Collect
from .support import fast_settings

UR_REFUSAL = "the real UR10e cell provider is not available in this build yet"


def _png(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="PNG")
    return buf.getvalue()


class RecordingCell:
    """A cell that records every call; its captures are synthetic images of a flat wall at
    ``0.5 + 0.01 * station`` m, its other stations are refused."""

    def __init__(self, scenes: Sequence[str] = ("cfrp_plate",)) -> None:
        self.calls: list[tuple[str, Any]] = []
        self._scenes = list(scenes)

    def scenes(self) -> list[str]:
        self.calls.append(("scenes", None))
        return list(self._scenes)

    def scene_info(self, scene: str) -> SceneInfo:
        self.calls.append(("scene_info", scene))
        return SceneInfo(name=scene, part="flat_plate", stations=3)

    def geometry(self, scene: str, station: int) -> Any:
        raise CellUnavailableError("no geometry in the recording cell")

    def capture(
        self,
        scene: str,
        station: int,
        *,
        look_at: Any = None,
        distance: float | None = None,
        seed: int = 0,
        errors: str = "exact",
        marker: str | None = None,
        match_stations: Sequence[int] = (),
    ) -> dict[str, bytes]:
        self.calls.append(("capture", (scene, station, seed, errors, marker)))
        w, h = 32, 24
        rgb = np.random.default_rng(seed).integers(0, 255, (h, w, 3), dtype=np.uint8)
        depth = np.full((h, w), 5000 + 100 * station, dtype=np.uint16)  # 100 µm units
        cam = {
            "width": w,
            "height": h,
            "K": [[40.0, 0, w / 2], [0, 40.0, h / 2], [0, 0, 1]],
            "depth_scale": 1e-4,
            "T_base_camera": np.eye(4).tolist(),
            "T_base_flange": np.eye(4).tolist(),
            "joint_positions": [0.0] * 6,
            "scene": scene,
            "station": station,
        }
        return {
            "rgb.png": _png(rgb),
            "depth.png": _png(depth),
            "camera.json": json.dumps(cam).encode(),
        }

    def scan_station(self, scene: str, station: int, **kw: Any) -> Any:
        self.calls.append(("scan_station", (scene, station)))
        raise CellUnavailableError("the recording cell has no scan station")

    def csfa_station(self, scene: str, station: int, **kw: Any) -> Any:
        self.calls.append(("csfa_station", (scene, station, tuple(kw["start_point"]))))
        raise CellUnavailableError("the recording cell has no csfa station")

    def tap(self, scene: str, station: int, *args: Any, **kw: Any) -> Any:
        self.calls.append(("tap", (scene, station)))
        raise CellUnavailableError("the recording cell has no tap tester")


@pytest.fixture
def no_process_cell() -> Iterator[None]:
    """Whatever a test installs as this process's cell is dropped after it."""
    install_cell(None)
    yield
    install_cell(None)


def _context(
    factory: sessionmaker[Session], tmp_path: Path, cell: CellProvider | None, kind: str
) -> tuple[JobContext, ArtifactStore]:
    with factory() as s:
        job_id = submit(s, kind=kind, params={"scene": "cfrp_plate"} | _PARAMS[kind]).id
    claim = lifecycle.claim(factory, job_id=job_id, worker_id="test")
    assert claim is not None
    store = ArtifactStore(tmp_path / "artifacts")
    ctx = JobContext(
        job_id=job_id,
        attempt=1,
        settings=fast_settings(tmp_path, "sqlite://"),
        session_factory=factory,
        store=store,
        events=Collect(),
        timeout_s=60.0,
        cell=cell,
    )
    return ctx, store


_PARAMS: dict[str, dict[str, Any]] = {
    "sim.capture": {"station": 2, "seed": 7},
    "csfa": {"station": 1, "start_point": [0.6, 0.1, 0.2]},
}


def test_the_setting_selects_the_cell(monkeypatch: pytest.MonkeyPatch) -> None:
    assert Settings().cell == "sim"
    assert isinstance(open_cell(Settings(cell="sim")), SimCellProvider)
    monkeypatch.setenv("HULLSCAN_CELL", "ur")
    assert Settings().cell == "ur"
    monkeypatch.setenv("HULLSCAN_CELL", "robot")
    with pytest.raises(ValidationError, match="cell"):
        Settings()


def test_the_ur_cell_is_refused_at_start_up(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    ur = fast_settings(tmp_path, f"sqlite:///{tmp_path / 'db.sqlite'}", cell="ur")
    with pytest.raises(CellUnavailableError, match=UR_REFUSAL):
        create_app(ur)
    with pytest.raises(CellUnavailableError, match=UR_REFUSAL), worker_services(ur):
        pass
    env = {"HULLSCAN_CELL": "ur", "HULLSCAN_DATA_DIR": str(tmp_path / "data")}
    res = CliRunner().invoke(cli_app, ["run", "--no-viewer"], env=env)
    assert res.exit_code == 2 and UR_REFUSAL in res.output
    assert not (tmp_path / "data").exists()  # refused before the database is created
    monkeypatch.setenv("HULLSCAN_CELL", "ur")
    get_settings.cache_clear()
    try:
        res = CliRunner().invoke(cli_app, ["worker"])
    finally:
        get_settings.cache_clear()
    assert res.exit_code == 2 and UR_REFUSAL in res.output


def test_a_capture_job_drives_the_cell_it_is_given(
    factory: sessionmaker[Session], tmp_path: Path, no_process_cell: None
) -> None:
    cell = RecordingCell()
    ctx, store = _context(factory, tmp_path, cell, "sim.capture")
    kind = get_kind("sim.capture")
    result = kind.fn(
        ctx, kind.params.model_validate({"scene": "cfrp_plate"} | _PARAMS["sim.capture"])
    )
    assert cell.calls == [
        ("scene_info", "cfrp_plate"),
        ("capture", ("cfrp_plate", 2, 7, "exact", None)),
    ]
    with factory() as s:
        capture = load_capture(s, store, capture_id=result["capture_id"])
    expected_rgb = np.random.default_rng(7).integers(0, 255, (24, 32, 3), dtype=np.uint8)
    np.testing.assert_array_equal(capture.rgb, expected_rgb)
    np.testing.assert_array_equal(capture.depth_m, np.float32(0.52))  # station 2: 0.52 m


def test_a_csfa_job_asks_the_given_cell_for_its_station(
    factory: sessionmaker[Session], tmp_path: Path, no_process_cell: None
) -> None:
    cell = RecordingCell()
    ctx, _ = _context(factory, tmp_path, cell, "csfa")
    kind = get_kind("csfa")
    params = kind.params.model_validate({"scene": "cfrp_plate"} | _PARAMS["csfa"])
    with pytest.raises(JobError, match="no csfa station"):
        kind.fn(ctx, params)
    assert cell.calls == [
        ("scene_info", "cfrp_plate"),
        ("csfa_station", ("cfrp_plate", 1, (0.6, 0.1, 0.2))),
    ]


def test_a_worker_runs_jobs_on_its_process_cell(
    factory: sessionmaker[Session], db_url: str, tmp_path: Path, no_process_cell: None
) -> None:
    """Job params name the process cell's scenes, and the runner's context drives it."""
    cell = RecordingCell(scenes=("test_bay",))
    install_cell(cell)
    with factory() as s:
        job_id = submit(s, kind="sim.capture", params={"scene": "test_bay", "seed": 3}).id
    with factory() as s, pytest.raises(InvalidJobParamsError, match="built-in scenes: test_bay"):
        submit(s, kind="sim.capture", params={"scene": "cfrp_plate"})  # the simulator's scene
    claim = lifecycle.claim(factory, job_id=job_id, worker_id="test")
    assert claim is not None
    store = ArtifactStore(tmp_path / "artifacts")
    state = run_claimed(
        claim,
        settings=fast_settings(tmp_path, db_url),
        session_factory=factory,
        store=store,
        events=Collect(),
    )
    assert state == JobState.succeeded
    assert ("capture", ("test_bay", 0, 3, "exact", None)) in cell.calls
    with factory() as s:
        job = s.get(Job, job_id)
        assert job is not None and job.result is not None
        capture = load_capture(s, store, capture_id=job.result["capture_id"])
    assert capture.meta["scene"] == "test_bay"
