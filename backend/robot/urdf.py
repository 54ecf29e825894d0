"""URDF text of the UR10e with a flange tool, generated from :data:`UR10E`.

Links: ``base`` (robot base frame = DH frame 0), ``shoulder_link`` … ``wrist_3_link``
(frames ``L_i``, see :mod:`backend.robot.description`), ``flange`` (= DH frame 6), the
rigid ``tool`` body (frame = flange) and fixed frames ``ft``, ``tcp``, ``camera``,
``laser_0`` … ``laser_2``. URDF has no capsule, so each capsule becomes a cylinder and two
spheres (visual and collision).
"""

from __future__ import annotations

from xml.sax.saxutils import quoteattr

import numpy as np

from backend.core.arrays import F64
from backend.core.transforms import matrix_to_rpy

from .description import UR10E, Capsule, RobotDescription, collision_capsules, joint_ranges_comment
from .tool import ToolBox, ToolCalibration, load_tool_calibration


def _f(x: float) -> str:
    v = float(x)
    return "0" if v == 0.0 else f"{v:.17g}"


def _v(xs: F64 | tuple[float, ...]) -> str:
    return " ".join(_f(x) for x in xs)


def _origin(T: F64) -> str:
    return f'<origin xyz="{_v(T[:3, 3])}" rpy="{_v(matrix_to_rpy(T[:3, :3]))}"/>'


def rotation_z_to(v: F64) -> F64:
    """A rotation (3, 3) whose z axis is the unit vector along ``v`` (3,)."""
    z = np.asarray(v, dtype=np.float64)
    z = z / np.linalg.norm(z)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def _capsule_shapes(c: Capsule) -> list[tuple[F64, str]]:
    """(origin (4, 4), geometry xml) pieces of a capsule."""
    out: list[tuple[F64, str]] = []
    axis = c.p1 - c.p0
    length = float(np.linalg.norm(axis))
    if length > 1e-9:
        T = np.eye(4)
        T[:3, :3] = rotation_z_to(axis)
        T[:3, 3] = 0.5 * (c.p0 + c.p1)
        out.append((T, f'<cylinder radius="{_f(c.radius)}" length="{_f(length)}"/>'))
    for p in (c.p0, c.p1) if length > 1e-9 else (c.p0,):
        T = np.eye(4)
        T[:3, 3] = p
        out.append((T, f'<sphere radius="{_f(c.radius)}"/>'))
    return out


def _shape_xml(T: F64, geom: str, material: str, *, collision: bool = True) -> list[str]:
    lines = [
        f'    <visual>{_origin(T)}<geometry>{geom}</geometry><material name="{material}"/></visual>'
    ]
    if collision:
        lines.append(f"    <collision>{_origin(T)}<geometry>{geom}</geometry></collision>")
    return lines


def _inertial(mass: float, com: F64, inertia: F64) -> str:
    J = inertia
    return (
        f'    <inertial><origin xyz="{_v(com)}" rpy="0 0 0"/><mass value="{_f(mass)}"/>'
        f'<inertia ixx="{_f(J[0, 0])}" ixy="{_f(J[0, 1])}" ixz="{_f(J[0, 2])}" '
        f'iyy="{_f(J[1, 1])}" iyz="{_f(J[1, 2])}" izz="{_f(J[2, 2])}"/></inertial>'
    )


def _box_inertia(mass: float, half: F64) -> F64:
    a, b, c = 2 * half
    return mass / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])


def urdf_string(
    tool: ToolCalibration | str = "cw_probe", *, robot: RobotDescription = UR10E
) -> str:
    """URDF of the arm and a flange tool.

    Args:
        tool: Tool calibration or its name/path.
        robot: Arm description.

    Returns:
        URDF XML text (loadable with ``pinocchio.buildModelFromXML`` and viser's URDF loader).
    """
    cal = tool if isinstance(tool, ToolCalibration) else load_tool_calibration(tool)
    caps = collision_capsules(robot)
    L: list[str] = [f"<robot name={quoteattr(robot.name)}>"]
    L.append(joint_ranges_comment(robot))
    L.append('  <material name="arm"><color rgba="0.75 0.78 0.82 1"/></material>')
    L.append('  <material name="joint"><color rgba="0.2 0.45 0.7 1"/></material>')

    def link(name: str, body: list[str]) -> None:
        L.append(f'  <link name="{name}">')
        L.extend(body)
        L.append("  </link>")

    def fixed(name: str, parent: str, child: str, T: F64) -> None:
        L.append(
            f'  <joint name="{name}" type="fixed"><parent link="{parent}"/>'
            f'<child link="{child}"/>{_origin(T)}</joint>'
        )

    for i, lname in enumerate(robot.link_names):
        body: list[str] = []
        if i == 0:
            body.append(_inertial(4.0, np.array([0, 0, 0.05]), np.diag([0.01, 0.01, 0.015])))
        else:
            com, inertia = robot.inertia_link(i - 1)
            body.append(_inertial(float(robot.masses[i - 1]), com, inertia))
        for c in caps:
            if c.link == lname:
                for T, g in _capsule_shapes(c):
                    body.extend(_shape_xml(T, g, "arm"))
        link(lname, body)
        if i > 0:
            j = i - 1
            L.append(
                f'  <joint name="{robot.joint_names[j]}" type="revolute">'
                f'<parent link="{robot.link_names[i - 1]}"/><child link="{lname}"/>'
                f'{_origin(robot.joint_origin(j))}<axis xyz="0 0 1"/>'
                f'<limit lower="{_f(robot.q_min[j])}" upper="{_f(robot.q_max[j])}" '
                f'effort="{_f(robot.tau_max[j])}" velocity="{_f(robot.v_max[j])}"/></joint>'
            )

    link("flange", [])
    fixed("wrist_3_flange", robot.link_names[-1], "flange", np.eye(4))

    tool_body = [_inertial(cal.mass, cal.com_flange, _box_inertia(cal.mass, np.full(3, 0.05)))]
    boxes: list[tuple[ToolBox, bool]] = [(b, True) for b in cal.bodies]
    boxes += [(cal.probe_box(), True), (cal.face_box(), False)]
    for b, collide in boxes:
        geom = f'<box size="{_v(2 * b.half_extents)}"/>'
        L.append(f'  <material name="{b.name}"><color rgba="{_v(b.rgba)}"/></material>')
        tool_body.extend(_shape_xml(b.T_flange_box, geom, b.name, collision=collide))
    link("tool", tool_body)
    fixed("flange_tool", "flange", "tool", np.eye(4))
    for fname, T in cal.frames.items():
        link(fname, [])
        fixed(f"tool_{fname}", "tool", fname, T)
    L.append("</robot>")
    return "\n".join(L) + "\n"
