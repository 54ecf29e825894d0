"""The URDF, the MJCF and the DH chain describe the same robot and tool."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from backend.core.transforms import so3_log
from backend.robot import (
    UR10E,
    RobotModel,
    UnknownFrameError,
    collision_capsules,
    fk,
    link_poses,
    load_tool_calibration,
    mjcf_string,
    tool_boxes,
    urdf_string,
)

TOOLS = ["cw_probe", "tap_tester"]


def _configs(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(UR10E.q_min, UR10E.q_max, (n, 6))


def test_fk_matches_ur_analytic_ik_reference() -> None:
    ur = pytest.importorskip("ur_analytic_ik")
    q = _configs(50)
    ref = np.stack([ur.ur10e.forward_kinematics(*qi) for qi in q])
    np.testing.assert_allclose(fk(q), ref, atol=1e-12)


@pytest.mark.parametrize("tool", TOOLS)
def test_pinocchio_urdf_matches_dh(tool: str) -> None:
    model = RobotModel(tool)
    cal = model.tool
    for q in _configs(30, seed=1):
        T = fk(q)[0]
        np.testing.assert_allclose(model.frame_pose(q, "flange"), T, atol=1e-9)
        for name, T_f in cal.frames.items():
            np.testing.assert_allclose(model.frame_pose(q, name), T @ T_f, atol=1e-9)


def test_link_poses_match_pinocchio_links() -> None:
    model = RobotModel()
    q = _configs(10, seed=2)
    L = link_poses(q)
    for k, qk in enumerate(q):
        for i, name in enumerate(UR10E.link_names):
            np.testing.assert_allclose(L[k, i], model.frame_pose(qk, name), atol=1e-12)
    np.testing.assert_allclose(L[:, 6], fk(q), atol=1e-12)


@pytest.mark.parametrize("tool", TOOLS)
def test_mujoco_mjcf_matches_dh(tool: str) -> None:
    cal = load_tool_calibration(tool)
    m = mujoco.MjModel.from_xml_string(mjcf_string(cal))
    d = mujoco.MjData(m)
    assert m.nu == 6 and m.njnt == 7
    names = ["flange", *cal.frames]
    for q in _configs(30, seed=3):
        d.qpos[:6] = q
        d.qpos[6] = 0.0
        mujoco.mj_kinematics(m, d)
        T = fk(q)[0]
        for name in names:
            T_f = np.eye(4) if name == "flange" else cal.frames[name]
            T_exp = T @ T_f
            site = d.site(name)
            np.testing.assert_allclose(site.xpos, T_exp[:3, 3], atol=1e-9)
            np.testing.assert_allclose(site.xmat.reshape(3, 3), T_exp[:3, :3], atol=1e-9)
        # uncompressed probe face stands rest_offset beyond the tcp
        T_tcp = T @ cal.T_flange_tcp
        face = T_tcp[:3, 3] + cal.probe_rest_offset * T_tcp[:3, 2]
        np.testing.assert_allclose(d.site("probe_face").xpos, face, atol=1e-9)


def test_mjcf_joint_limits_and_probe() -> None:
    cal = load_tool_calibration("cw_probe")
    m = mujoco.MjModel.from_xml_string(mjcf_string(cal))
    for i, jn in enumerate(UR10E.joint_names):
        # UR's joint_limits.yaml: the elbow turns ±π (its link blocks it beyond), the rest ±2π
        lim = np.pi if jn == "elbow_joint" else 2 * np.pi
        np.testing.assert_allclose(m.joint(jn).range, [-lim, lim], rtol=1e-15)
        np.testing.assert_allclose(m.actuator(i).ctrlrange, [-lim, lim], rtol=1e-15)
        np.testing.assert_allclose(m.actuator(i).forcerange, [-UR10E.tau_max[i], UR10E.tau_max[i]])
    slide = m.joint("probe_slide")
    np.testing.assert_allclose(slide.range, [-cal.probe_travel, 0.0])
    assert slide.stiffness[0] == pytest.approx(cal.probe_stiffness)
    face = m.geom("probe_face")
    assert face.type[0] == mujoco.mjtGeom.mjGEOM_BOX
    np.testing.assert_allclose(2 * face.size[:2], [0.025, 0.025])
    assert m.opt.timestep == pytest.approx(0.002)
    assert {m.geom(i).type[0] for i in range(m.ngeom) if m.geom_bodyid[i] <= 7} >= {
        mujoco.mjtGeom.mjGEOM_CAPSULE
    }


@pytest.mark.parametrize("tool", TOOLS)
def test_mujoco_probe_spring_in_contact(tool: str) -> None:
    """Pressed onto a block at the tcp, the probe compresses and the F/T sees k·x."""
    cal = load_tool_calibration(tool)
    q = np.array([0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0])
    T = fk(q)[0] @ cal.T_flange_tcp
    assert T[2, 2] == pytest.approx(-1.0)  # tool points down
    xml = mjcf_string(cal, q0=q).replace(
        "<worldbody>",
        f'<worldbody><geom name="part" type="box" pos="{T[0, 3]} {T[1, 3]} {T[2, 3] - 0.05}" '
        'size="0.1 0.1 0.05"/>',
    )
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    f0 = d.sensor("ft_force").data.copy()  # tool weight only
    for _ in range(1500):
        mujoco.mj_step(m, d)
    x = -d.sensor("probe_compression").data[0]
    assert 0.6 * cal.probe_rest_offset < x <= cal.probe_rest_offset + 1e-4
    assert abs(d.qvel[6]) < 1e-6  # settled, no chatter
    df = d.sensor("ft_force").data - f0
    assert df[2] == pytest.approx(cal.probe_stiffness * x, rel=0.02)
    geoms = {m.geom(c.geom2).name for c in d.contact[: d.ncon]} | {
        m.geom(c.geom1).name for c in d.contact[: d.ncon]
    }
    assert geoms == {"part", "probe_face"}


def test_mujoco_position_actuators_track() -> None:
    m = mujoco.MjModel.from_xml_string(mjcf_string())
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    q0 = d.qpos[:6].copy()
    goal = q0 + np.array([0.3, -0.2, 0.3, 0.4, -0.5, 0.6])
    for k in range(750):  # smooth 1 s move at 500 Hz, then hold 0.5 s
        s = min(k / 500, 1.0)
        d.ctrl[:] = q0 + (3 * s * s - 2 * s**3) * (goal - q0)
        mujoco.mj_step(m, d)
    np.testing.assert_allclose(d.qpos[:6], goal, atol=1e-4)


@pytest.mark.parametrize("frame", ["flange", "tcp", "camera"])
def test_jacobian_matches_finite_differences(frame: str) -> None:
    model = RobotModel()
    eps = 1e-7
    for q in _configs(5, seed=4):
        J = model.jacobian(q, frame)
        T0 = model.frame_pose(q, frame)
        Jn = np.zeros((6, 6))
        for j in range(6):
            dq = np.zeros(6)
            dq[j] = eps
            T1 = model.frame_pose(q + dq, frame)
            Jn[:3, j] = (T1[:3, 3] - T0[:3, 3]) / eps
            Jn[3:, j] = so3_log(T1[:3, :3] @ T0[:3, :3].T) / eps
        np.testing.assert_allclose(J, Jn, atol=2e-6)


def test_unknown_frame_names_the_known_ones() -> None:
    with pytest.raises(UnknownFrameError, match=r"known frames: .*tcp"):
        RobotModel().frame_pose(np.zeros(6), "gripper")


def test_urdf_loads_in_pinocchio_with_limits() -> None:
    model = pin.buildModelFromXML(urdf_string("cw_probe"))
    assert model.nq == 6
    lim = np.array([2, 2, 1, 2, 2, 2]) * np.pi
    np.testing.assert_allclose(model.upperPositionLimit, lim, rtol=1e-15)
    np.testing.assert_allclose(model.lowerPositionLimit, -lim, rtol=1e-15)
    np.testing.assert_allclose(model.velocityLimit, UR10E.v_max)
    assert model.velocityLimit[0] == pytest.approx(np.deg2rad(120))
    assert model.velocityLimit[3] == pytest.approx(np.deg2rad(180))
    total = sum(model.inertias[i].mass for i in range(1, model.njoints))
    assert total == pytest.approx(UR10E.masses.sum() + 1.1, rel=1e-6)


def test_collision_capsules_cover_the_arm() -> None:
    caps = collision_capsules()
    assert {c.link for c in caps} == set(UR10E.link_names)
    L = link_poses(_configs(1, seed=5))[0]
    index = {n: i for i, n in enumerate(UR10E.link_names)}

    def inside(p_base: np.ndarray) -> bool:
        for c in caps:
            T = L[index[c.link]]
            a, b = T[:3, :3] @ c.p0 + T[:3, 3], T[:3, :3] @ c.p1 + T[:3, 3]
            t = np.clip((p_base - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
            if np.linalg.norm(a + t * (b - a) - p_base) < c.radius:
                return True
        return False

    # every joint centre and the flange lie inside the capsules; a point 0.3 m off does not
    for i in range(1, 7):
        assert inside(L[i][:3, 3]), UR10E.link_names[i]
    assert not inside(L[6][:3, 3] + 0.3 * L[6][:3, 2])


def test_tool_boxes_exclude_probe_face() -> None:
    cal = load_tool_calibration("cw_probe")
    boxes = tool_boxes(cal)
    names = [b.name for b in boxes]
    assert "probe_face" not in names and "probe_body" in names and "camera_body" in names
    probe = boxes[names.index("probe_body")]
    # the probe body ends behind the face, which ends at the tcp
    tip = probe.T_flange_box[:3, 3] + probe.half_extents[2] * probe.T_flange_box[:3, 2]
    assert 0 < cal.T_flange_tcp[2, 3] - tip[2] <= 0.005
