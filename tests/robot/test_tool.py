"""Tool calibration files: geometry the thesis describes and validation errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from backend.robot import ToolCalibrationError, load_tool_calibration
from backend.robot.tool import TOOLS_DIR


@pytest.mark.parametrize("name", ["cw_probe", "tap_tester"])
def test_builtin_tool_geometry(name: str) -> None:
    cal = load_tool_calibration(name)
    tcp = cal.T_flange_tcp
    assert 0.19 <= tcp[2, 3] <= 0.25 and np.allclose(tcp[:2, 3], 0)
    np.testing.assert_allclose(tcp[:3, 2], [0, 0, 1])  # probe axis along flange z
    assert cal.nominal_force == pytest.approx(50.0)
    # lasers: 120° apart around the probe axis, beams parallel to it, ~30 mm from the surface
    p = cal.T_flange_laser[:, :3, 3]
    ang = np.sort(np.arctan2(p[:, 1], p[:, 0]))
    np.testing.assert_allclose(np.diff(ang), 2 * np.pi / 3, atol=1e-9)
    assert np.all(np.abs(np.hypot(p[:, 0], p[:, 1]) - 0.042) < 0.005)
    np.testing.assert_allclose(cal.T_flange_laser[:, :3, 2], np.tile([0, 0, 1], (3, 1)), atol=1e-12)
    np.testing.assert_allclose(tcp[2, 3] - p[:, 2], cal.laser_range, atol=1e-12)
    # camera: optical frame right-handed, looking along the probe, axis through the tool
    # axis 0.4-0.6 m ahead, beside the probe (not in front of it)
    R = cal.T_flange_camera[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    z, c = R[:, 2], cal.T_flange_camera[:3, 3]
    assert z[2] > 0.95
    t = -c[1] / z[1]  # where the optical axis crosses the flange xz-plane (the tool axis)
    hit = c + t * z
    assert 0.4 <= t <= 0.6 and abs(hit[0]) < 1e-9
    assert c[2] < tcp[2, 3] - 0.05 and np.hypot(c[0], c[1]) > 0.05
    # tcp beyond the F/T sensor, which sits on the flange
    assert 0 < cal.T_flange_ft[2, 3] < tcp[2, 3]
    assert cal.source.is_file()


def _write(tmp_path: Path, edit) -> Path:  # type: ignore[no-untyped-def]
    raw = yaml.safe_load((TOOLS_DIR / "cw_probe.yaml").read_text())
    edit(raw)
    path = tmp_path / "tool.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


@pytest.mark.parametrize(
    ("edit", "field", "message"),
    [
        (lambda r: r["lasers"][1].update(xyz=[0.0, 0.1]), "lasers.1.xyz.2", "lasers.1.xyz.2"),
        (lambda r: r["probe"].update(stiffness=-5.0), "probe.stiffness", "greater than 0"),
        (lambda r: r["camera"].update(rpy=[0, "a", 0]), "camera.rpy.1", "camera.rpy.1"),
        (lambda r: r.update(colour="red"), "colour", "Extra inputs"),
        (lambda r: r.pop("tcp"), "tcp", "Field required"),
        (lambda r: r["lasers"].pop(), "lasers", "at least 3"),
        (lambda r: r["bodies"][0].update(parent="elbow"), "bodies.0.parent", "flange"),
        (lambda r: r["probe"].update(rest_offset=0.02), "probe.rest_offset", "must not exceed"),
        (lambda r: r["tcp"].update(xyz=[0, 0, 0.30]), "lasers.0.xyz", "measuring window"),
        (lambda r: r["lasers"][2].update(rpy=[np.pi, 0, 0]), "lasers.2.rpy", "positive component"),
    ],
)
def test_validation_errors_name_the_field(tmp_path: Path, edit, field: str, message: str) -> None:  # type: ignore[no-untyped-def]
    path = _write(tmp_path, edit)
    with pytest.raises(ToolCalibrationError, match=message) as info:
        load_tool_calibration(path)
    assert info.value.field == field
    assert str(path) in info.value.message


def test_unchanged_copy_loads_like_the_builtin(tmp_path: Path) -> None:
    cal = load_tool_calibration(_write(tmp_path, lambda r: None))
    np.testing.assert_allclose(
        cal.T_flange_camera, load_tool_calibration("cw_probe").T_flange_camera
    )


def test_missing_and_malformed_files(tmp_path: Path) -> None:
    with pytest.raises(ToolCalibrationError, match="neither a built-in tool") as info:
        load_tool_calibration(tmp_path / "nope.yaml")
    assert info.value.field == "tool"
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    with pytest.raises(ToolCalibrationError, match="not valid YAML"):
        load_tool_calibration(bad)


def test_calibration_arrays_are_read_only() -> None:
    cal = load_tool_calibration("cw_probe")
    with pytest.raises(ValueError):
        cal.T_flange_tcp[0, 3] = 1.0
