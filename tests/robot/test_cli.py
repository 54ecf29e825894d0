"""`hullscan robot export` writes models that pinocchio and MuJoCo load."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from typer.testing import CliRunner

from backend.cli.main import app
from backend.robot import fk, load_tool_calibration


@pytest.mark.parametrize("tool", ["cw_probe", "tap_tester"])
def test_export_writes_loadable_files(tmp_path: Path, tool: str) -> None:
    result = CliRunner().invoke(app, ["robot", "export", "--out", str(tmp_path), "--tool", tool])
    assert result.exit_code == 0, result.output
    urdf, mjcf, cal_file = (
        tmp_path / "ur10e.urdf",
        tmp_path / "ur10e.xml",
        tmp_path / f"{tool}.yaml",
    )
    assert urdf.is_file() and mjcf.is_file() and cal_file.is_file()

    model = pin.buildModelFromUrdf(str(urdf))
    data = model.createData()
    q = np.array([0.1, -1.2, 1.3, -0.4, 0.8, 0.2])
    pin.framesForwardKinematics(model, data, q)
    cal = load_tool_calibration(cal_file)
    T_tcp = data.oMf[model.getFrameId("tcp")].homogeneous
    np.testing.assert_allclose(T_tcp, fk(q)[0] @ cal.T_flange_tcp, atol=1e-9)

    m = mujoco.MjModel.from_xml_path(str(mjcf))
    assert m.site("tcp").id >= 0 and m.geom("probe_face").id >= 0
    # both models and the command's output carry UR's joint ranges: elbow ±π, the rest ±2π
    np.testing.assert_allclose(
        model.upperPositionLimit, [2 * np.pi] * 2 + [np.pi] + [2 * np.pi] * 3
    )
    np.testing.assert_allclose(m.joint("elbow_joint").range, [-np.pi, np.pi])
    np.testing.assert_allclose(m.joint("wrist_3_joint").range, [-2 * np.pi, 2 * np.pi])
    assert "elbow_joint: [-3.14159, 3.14159] rad (±180°)" in result.output
    assert "shoulder_pan_joint: [-6.28319, 6.28319] rad (±360°)" in result.output
    assert "joint_limits.yaml" in urdf.read_text() and "joint_limits.yaml" in mjcf.read_text()


def test_export_rejects_unknown_tool(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["robot", "export", "--out", str(tmp_path), "--tool", "drill"])
    assert result.exit_code == 2
    assert "neither a built-in tool" in result.output
