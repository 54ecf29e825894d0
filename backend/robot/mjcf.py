"""MJCF text (MuJoCo) of the UR10e with a flange tool, generated from :data:`UR10E`.

Only text is produced here: ``backend`` never imports mujoco.

Model layout (body frames equal the URDF link frames):

- ``base`` (welded to the world at ``T_world_base``) → ``shoulder_link`` … ``wrist_3_link``
  with hinge joints named as in :data:`JOINT_NAMES`, ranges ``[q_min, q_max]`` of the
  description (UR10e: elbow ±π, the others ±2π), armature and damping.
- ``tool`` (frame = flange) child of ``wrist_3_link``: rigid tool boxes, sites ``ft``,
  ``tcp``, ``camera``, ``laser_0`` … ``laser_2`` (site z = beam direction).
- ``probe`` child of ``tool`` on the slide joint ``probe_slide`` along tcp z: range
  ``[-travel, 0]`` (0 = uncompressed, face ``rest_offset`` beyond the tcp), spring
  ``stiffness``/``damping`` from the calibration; geoms ``probe_body`` and ``probe_face``
  (the contact face, a box) and site ``probe_face`` at the face centre. The face has
  ``priority="1"`` so its stiff contact parameters (solref 4 ms) and couplant-like friction
  (μ = 0.3) win over those of the part it touches.
- Position actuators (one per arm joint, same names as the joints without ``_joint``)
  with torque limits, for 500 Hz control (timestep 2 ms, implicitfast integrator).
- Sensors ``ft_force``/``ft_torque`` at site ``ft`` (MuJoCo convention: the wrench the
  wrist exerts on the tool subtree, in the ``ft`` site frame, torque about the site) and
  ``probe_compression`` (slide joint position [m], negative when compressed).
- Arm and tool bodies are gravity-compensated (``gravcomp="1"``), as the UR controller
  does for arm and payload, so the joint actuators need no gravity feed-forward. The F/T
  sensor still sees the tool's weight, as a real one does: subtract ``(mass + probe_mass)·g``
  at the tool's centre of mass (or zero the sensor before contact).
- Arm/tool geoms have ``contype=1 conaffinity=0``: they touch scene geoms with the default
  ``conaffinity=1`` but not each other.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from backend.core.arrays import F64
from backend.core.transforms import quat_wxyz_from_matrix

from .description import UR10E, RobotDescription, collision_capsules, joint_ranges_comment
from .tool import ToolCalibration, load_tool_calibration

CONTROL_TIMESTEP = 0.002
"""Simulation timestep [s] matching the 500 Hz UR RTDE control rate."""

_KP = (1.0e5, 1.0e5, 5.0e4, 1.0e4, 1.0e4, 1.0e4)  # [N·m/rad]
_KV = (2000.0, 2000.0, 1000.0, 100.0, 100.0, 100.0)  # [N·m·s/rad]
_ARMATURE = (1.0, 1.0, 0.5, 0.15, 0.15, 0.15)  # reflected rotor inertia [kg·m²]
_DAMPING = (5.0, 5.0, 3.0, 1.0, 1.0, 1.0)  # joint friction-like damping [N·m·s/rad]


def _f(x: float) -> str:
    v = float(x)
    return "0" if v == 0.0 else f"{v:.17g}"


def _v(xs: ArrayLike) -> str:
    return " ".join(_f(x) for x in np.asarray(xs, dtype=np.float64).ravel())


def _pose_attr(T: F64) -> str:
    return f'pos="{_v(T[:3, 3])}" quat="{_v(quat_wxyz_from_matrix(T[:3, :3]))}"'


def _inertial(mass: float, com: F64, inertia: F64) -> str:
    J = inertia
    full = [J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2]]
    return f'<inertial pos="{_v(com)}" mass="{_f(mass)}" fullinertia="{_v(full)}"/>'


def _box_inertia(mass: float, half: F64) -> F64:
    a, b, c = 2 * np.asarray(half)
    return mass / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])


def _rgba(rgba: tuple[float, float, float, float]) -> str:
    return _v(rgba)


def mjcf_string(
    tool: ToolCalibration | str = "cw_probe",
    *,
    robot: RobotDescription = UR10E,
    T_world_base: ArrayLike | None = None,
    q0: ArrayLike | None = None,
    model_name: str | None = None,
) -> str:
    """MJCF of the arm and a flange tool (a complete ``<mujoco>`` document).

    Args:
        tool: Tool calibration or its name/path.
        robot: Arm description.
        T_world_base: Pose (4, 4) of the robot base in the MuJoCo world; identity by default.
        q0: Initial joint angles (6,) [rad] (``qpos0`` and the actuators' first targets are
            up to the simulator); default a folded pose clear of the floor.
        model_name: ``<mujoco model=…>``; default ``"<robot>_<tool>"``.

    Returns:
        MJCF XML text.
    """
    cal = tool if isinstance(tool, ToolCalibration) else load_tool_calibration(tool)
    T_wb = np.eye(4) if T_world_base is None else np.asarray(T_world_base, dtype=np.float64)
    q_init = np.asarray(
        [0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0] if q0 is None else q0,
        dtype=np.float64,
    )
    name = model_name or f"{robot.name}_{cal.name}"
    caps = collision_capsules(robot)
    L: list[str] = [
        f'<mujoco model="{name}">',
        joint_ranges_comment(robot),
        '  <compiler angle="radian" autolimits="true"/>',
        f'  <option timestep="{_f(CONTROL_TIMESTEP)}" integrator="implicitfast"/>',
        "  <default>",
        '    <default class="arm">',
        '      <geom contype="1" conaffinity="0" group="2" rgba="0.75 0.78 0.82 1"/>',
        '      <site group="4" size="0.006" rgba="1 0.2 0.2 1"/>',
        "    </default>",
        "  </default>",
        "  <worldbody>",
    ]
    indent = "    "
    L.append(f'{indent}<body name="base" childclass="arm" {_pose_attr(T_wb)}>')
    L.append(f"{indent}  " + _inertial(4.0, np.array([0, 0, 0.05]), np.diag([0.01, 0.01, 0.015])))
    L.append(f'{indent}  <site name="base"/>')

    def add_capsules(link: str, ind: str) -> None:
        for k, c in enumerate(c for c in caps if c.link == link):
            L.append(
                f'{ind}<geom name="{link}_capsule_{k}" type="capsule" '
                f'fromto="{_v(c.p0)} {_v(c.p1)}" size="{_f(c.radius)}"/>'
            )

    add_capsules("base", indent + "  ")
    for i in range(6):
        ind = indent + "  " * (i + 1)
        com, inertia = robot.inertia_link(i)
        L.append(
            f'{ind}<body name="{robot.link_names[i + 1]}" '
            f'{_pose_attr(robot.joint_origin(i))} gravcomp="1">'
        )
        L.append(f"{ind}  " + _inertial(float(robot.masses[i]), com, inertia))
        L.append(
            f'{ind}  <joint name="{robot.joint_names[i]}" type="hinge" axis="0 0 1" '
            f'range="{_f(robot.q_min[i])} {_f(robot.q_max[i])}" ref="0" '
            f'armature="{_f(_ARMATURE[i])}" damping="{_f(_DAMPING[i])}"/>'
        )
        add_capsules(robot.link_names[i + 1], ind + "  ")
    ind = indent + "  " * 7
    L.append(f'{ind}<site name="flange"/>')
    _tool_xml(L, cal, ind)
    for i in range(6, -1, -1):
        L.append(f"{indent}{'  ' * i}</body>")
    L.append("  </worldbody>")

    L.append("  <actuator>")
    for i, jn in enumerate(robot.joint_names):
        L.append(
            f'    <position name="{jn.removesuffix("_joint")}" joint="{jn}" '
            f'kp="{_f(_KP[i])}" kv="{_f(_KV[i])}" '
            f'ctrlrange="{_f(robot.q_min[i])} {_f(robot.q_max[i])}" '
            f'forcerange="{_f(-robot.tau_max[i])} {_f(robot.tau_max[i])}"/>'
        )
    L.append("  </actuator>")
    L.append("  <sensor>")
    L.append('    <force name="ft_force" site="ft"/>')
    L.append('    <torque name="ft_torque" site="ft"/>')
    L.append('    <jointpos name="probe_compression" joint="probe_slide"/>')
    L.append("  </sensor>")
    L.append("  <keyframe>")
    L.append(f'    <key name="home" qpos="{_v(q_init)} 0" ctrl="{_v(q_init)}"/>')
    L.append("  </keyframe>")
    L.append("</mujoco>")
    return "\n".join(L) + "\n"


def _tool_xml(L: list[str], cal: ToolCalibration, ind: str) -> None:
    """Append the ``tool`` body (frame = flange) with its sites and the sprung probe."""
    L.append(f'{ind}<body name="tool" pos="0 0 0" gravcomp="1">')
    i2 = ind + "  "
    L.append(i2 + _inertial(cal.mass, cal.com_flange, _box_inertia(cal.mass, np.full(3, 0.05))))
    for b in cal.bodies:
        L.append(
            f'{i2}<geom name="{b.name}" type="box" size="{_v(b.half_extents)}" '
            f'{_pose_attr(b.T_flange_box)} rgba="{_rgba(b.rgba)}"/>'
        )
    for fname, T in cal.frames.items():
        L.append(f'{i2}<site name="{fname}" {_pose_attr(T)}/>')

    # Probe body frame: the face centre when uncompressed (rest_offset beyond the tcp).
    T_rest = cal.T_flange_tcp.copy()
    T_rest[:3, 3] += cal.probe_rest_offset * cal.T_flange_tcp[:3, 2]
    face_t = 2.0 * float(cal.face_box().half_extents[2])
    hx, hy = 0.5 * cal.probe_face_size
    hz = 0.5 * (cal.probe_height - face_t)
    probe_inertia = _box_inertia(cal.probe_mass, np.array([hx, hy, 0.5 * cal.probe_height]))
    L.append(f'{i2}<body name="probe" {_pose_attr(T_rest)} gravcomp="1">')
    i3 = i2 + "  "
    L.append(
        i3 + _inertial(cal.probe_mass, np.array([0, 0, -0.5 * cal.probe_height]), probe_inertia)
    )
    L.append(
        f'{i3}<joint name="probe_slide" type="slide" axis="0 0 1" '
        f'range="{_f(-cal.probe_travel)} 0" stiffness="{_f(cal.probe_stiffness)}" '
        f'springref="0" damping="{_f(cal.probe_damping)}"/>'
    )
    L.append(
        f'{i3}<geom name="probe_body" type="box" size="{_v([hx, hy, hz])}" '
        f'pos="0 0 {_f(-face_t - hz)}" rgba="0.9 0.75 0.2 1"/>'
    )
    L.append(
        f'{i3}<geom name="probe_face" type="box" size="{_v([hx, hy, 0.5 * face_t])}" '
        f'pos="0 0 {_f(-0.5 * face_t)}" rgba="0.2 0.2 0.2 1" priority="1" '
        f'solref="{_f(2 * CONTROL_TIMESTEP)} 1" solimp="0.95 0.99 0.0005" '
        f'friction="0.3 0.005 0.0001"/>'
    )
    L.append(f'{i3}<site name="probe_face"/>')
    L.append(f"{i2}</body>")
    L.append(f"{ind}</body>")
