"""``hullscan plan --cell FILE``: the station's cell description reaches the planner;
a bad file is a clear error (exit 2, nothing written). The plan job's ``cell`` field."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import typer
import yaml
from pydantic import ValidationError
from typer.testing import CliRunner

from backend.cli.plan import register
from backend.perception.roi import Roi
from tests.planning.conftest import HullCase, roi_on_surface
from tests.planning.test_plan import write_capture_dir

BOX = {"type": "box", "center": [0.95, 0.35, 0.35], "size": [0.08, 0.3, 0.5]}
"""A fixture between the robot and the right part of the region (y > 0.2 m) [m]."""


def app() -> typer.Typer:
    a = typer.Typer()
    register(a)

    @a.command("noop")
    def _noop() -> None:  # a second command keeps typer from collapsing the group
        pass

    return a


def test_cli_plans_with_a_cell_file(hull_case: HullCase, tmp_path: Path) -> None:
    cap_dir = write_capture_dir(hull_case.capture, tmp_path / "cap")
    roi = tmp_path / "roi.json"
    region = Roi((roi_on_surface(hull_case.scene, hull_case.cloud, (-0.1, 0.5), (0.2, 0.5)),))
    roi.write_text(json.dumps(region.to_json()))
    out = tmp_path / "plan.json"
    args = ["plan", "--capture", str(cap_dir), "--roi", str(roi), "--out", str(out)]
    args += ["--spacing", "0.04", "--min-coverage", "0"]
    res = CliRunner().invoke(app(), args)
    assert res.exit_code == 0, res.output
    plain = json.loads(out.read_text())["meta"]
    assert plain["n_rejected"] == 0
    cell = tmp_path / "cell.yaml"
    cell.write_text(yaml.safe_dump({"mount_z_m": 0.0, "fixtures": [BOX]}))
    out.unlink()
    res = CliRunner().invoke(app(), [*args, "--cell", str(cell)])
    assert res.exit_code == 0, res.output
    meta = json.loads(out.read_text())["meta"]
    print(f"without the cell {plain['n_waypoints']} waypoints, with it {meta['n_waypoints']}")
    # the waypoints behind the box (measured 202 of 359) are rejected as collisions
    assert meta["n_waypoints"] < plain["n_waypoints"] - 150
    assert meta["rejection_breakdown"].get("collision", 0) > 150
    assert "collision" in res.output
    # the same file as JSON
    out.unlink()
    cell_json = tmp_path / "cell.json"
    cell_json.write_text(json.dumps({"fixtures": [BOX]}))
    res = CliRunner().invoke(app(), [*args, "--cell", str(cell_json)])
    assert res.exit_code == 0, res.output
    assert json.loads(out.read_text())["meta"]["n_waypoints"] == meta["n_waypoints"]


def test_cli_refuses_a_bad_cell_file(tmp_path: Path) -> None:
    """Checked before anything else is read: a missing capture is not even looked at."""
    out = tmp_path / "plan.json"
    args = ["plan", "--capture", str(tmp_path / "none"), "--roi", str(tmp_path / "none.json")]
    args += ["--out", str(out)]
    bad = tmp_path / "cell.yaml"
    bad.write_text(yaml.safe_dump({"fixtures": [{**BOX, "size": [0.08, -0.3, 0.5]}]}))
    res = CliRunner().invoke(app(), [*args, "--cell", str(bad)])
    assert res.exit_code == 2, res.output
    assert "fixtures.0.box.size.1" in res.output and "nothing written" in res.output
    assert not out.exists()
    res = CliRunner().invoke(app(), [*args, "--cell", str(tmp_path / "missing.yaml")])
    assert res.exit_code == 2 and "cannot read cell file" in res.output
    typo = tmp_path / "typo.json"
    typo.write_text(json.dumps({"fixture": [BOX]}))
    res = CliRunner().invoke(app(), [*args, "--cell", str(typo)])
    assert res.exit_code == 2 and "fixture: Extra inputs are not permitted" in res.output
    assert not out.exists()


def test_cli_help_explains_the_cell_option() -> None:
    from backend.cli.main import app as hullscan  # its help keeps the units in brackets

    res = CliRunner().invoke(hullscan, ["plan", "--help"], env={"COLUMNS": "200"})
    assert res.exit_code == 0
    text = " ".join(res.output.split())
    assert "--cell" in text and "docs/collision.md" in text and "[m, rad]" in text


def test_plan_job_takes_a_cell() -> None:
    from backend.jobs.kinds_plan import PlanParams

    roi = {"polygons": [[[0, 0], [10, 0], [10, 10]]]}
    cap = "0" * 32  # a capture id: the job names stored captures only
    p = PlanParams.model_validate({"capture_id": cap, "roi": roi, "cell": {"fixtures": [BOX]}})
    assert p.cell_description() is not None
    assert p.cell_description().fixtures[0].size == (0.08, 0.3, 0.5)  # type: ignore[union-attr]
    assert PlanParams.model_validate({"capture_id": cap, "roi": roi}).cell_description() is None
    with pytest.raises(ValidationError, match=r"fixtures\.0\.box\.size\.1"):
        PlanParams.model_validate(
            {"capture_id": cap, "roi": roi, "cell": {"fixtures": [{**BOX, "size": [1, -1, 1]}]}}
        )
    assert "cell" in PlanParams.model_json_schema()["properties"]
