"""The one description of the UR10e arm that every robot model is generated from.

Kinematics are Universal Robots' published *standard* DH parameters. Frame ``i`` of the
DH chain is reached from frame ``i-1`` by ``Rz(θ_i) Tz(d_i) Tx(a_i) Rx(α_i)``; the robot
``base`` frame is DH frame 0 (z up along joint 1) and the ``flange`` is DH frame 6 (z out
of the tool flange), which is also UR's controller convention.

URDF and MJCF need a fixed offset *before* each joint rotation, so the link frames used
here are ``L_i = F_{i-1} · Tx(a_{i-1}) Rx(α_{i-1}) Tz(d_i) · Rz(θ_i)`` (``Tz`` and ``Rz``
commute, so this is the same chain). Because ``a_6 = α_6 = 0`` the last link frame
``wrist_3_link`` coincides with the flange. Collision capsules and inertias are expressed
in these link frames.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from backend.core.arrays import F64

JOINT_NAMES: tuple[str, ...] = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
LINK_NAMES: tuple[str, ...] = (
    "base",
    "shoulder_link",
    "upper_arm_link",
    "forearm_link",
    "wrist_1_link",
    "wrist_2_link",
    "wrist_3_link",
)


def _ro(a: F64) -> F64:
    a = np.array(a, dtype=np.float64)
    a.flags.writeable = False
    return a


@dataclass(frozen=True, eq=False)
class RobotDescription:
    """Kinematic and dynamic parameters of a 6-axis UR arm (standard DH).

    Attributes:
        name: Model name.
        d: DH link offsets (6,) [m].
        a: DH link lengths (6,) [m].
        alpha: DH link twists (6,) [rad].
        q_min: Lower joint limits (6,) [rad]; every configuration anything plans, commands
            or captures stays within ``[q_min, q_max]``.
        q_max: Upper joint limits (6,) [rad].
        v_max: Joint speed limits (6,) [rad/s].
        a_max: Joint acceleration limits used for time parameterisation (6,) [rad/s²].
        tau_max: Joint torque limits (6,) [N·m].
        masses: Link masses (6,) [kg] of shoulder … wrist_3.
        com_dh: Centres of mass (6, 3) [m], each in its DH frame ``i`` (UR's convention).
        radii: Nominal link radii (6,) [m] used for inertia estimates.
    """

    name: str
    d: F64
    a: F64
    alpha: F64
    q_min: F64
    q_max: F64
    v_max: F64
    a_max: F64
    tau_max: F64
    masses: F64
    com_dh: F64
    radii: F64
    joint_names: tuple[str, ...] = field(default=JOINT_NAMES)
    link_names: tuple[str, ...] = field(default=LINK_NAMES)

    def __post_init__(self) -> None:
        for name in ("d", "a", "alpha", "q_min", "q_max", "v_max", "a_max", "tau_max"):
            arr = _ro(getattr(self, name))
            if arr.shape != (6,):
                raise ValueError(f"{name} must have shape (6,), got {arr.shape}")
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "masses", _ro(self.masses))
        object.__setattr__(self, "com_dh", _ro(self.com_dh))
        object.__setattr__(self, "radii", _ro(self.radii))

    def joint_ranges_text(self) -> list[str]:
        """One line per joint: ``"elbow_joint: [-3.14159, 3.14159] rad (±180°)"``."""
        out = []
        for name, lo, hi in zip(self.joint_names, self.q_min, self.q_max, strict=True):
            deg = (
                f"±{np.degrees(hi):.0f}°"
                if lo == -hi
                else f"{np.degrees(lo):.0f}° to {np.degrees(hi):.0f}°"
            )
            out.append(f"{name}: [{lo:.6g}, {hi:.6g}] rad ({deg})")
        return out

    @property
    def reach(self) -> float:
        """Distance [m] from the shoulder axis to the wrist centre, fully stretched."""
        return float(abs(self.a[1]) + abs(self.a[2]))

    def joint_origin(self, i: int) -> F64:
        """Fixed transform (4, 4) from link frame ``L_{i-1}`` to joint ``i`` (0-based).

        ``Tx(a_{i-1}) Rx(α_{i-1}) Tz(d_i)``; for the first joint the parent is ``base``.
        """
        T = np.eye(4)
        if i > 0:
            T = _tx(self.a[i - 1]) @ _rx(self.alpha[i - 1])
        return T @ _tz(self.d[i])

    def link_to_dh(self, i: int) -> F64:
        """Transform (4, 4) from link frame ``L_i`` to DH frame ``F_i`` (0-based): ``Tx(a_i) Rx(α_i)``."""
        return _tx(self.a[i]) @ _rx(self.alpha[i])

    def inertia_link(self, i: int) -> tuple[F64, F64]:
        """Centre of mass (3,) and inertia tensor (3, 3) [kg·m²] of link ``i`` in ``L_i``.

        UR publishes masses and centres of mass; the inertia is that of a solid cylinder of
        the link's length and radius (an approximation good enough for simulation).
        """
        m = float(self.masses[i])
        r = float(self.radii[i])
        length = max(float(abs(self.a[i])), 2.0 * r)
        # A rod along x for the two long links, a short cylinder about z otherwise.
        if abs(self.a[i]) > 0:
            Ixx = 0.5 * m * r**2
            Iyy = Izz = m * (3 * r**2 + length**2) / 12.0
            I_dh = np.diag([Ixx, Iyy, Izz])
        else:
            h = 2.0 * r
            Izz = 0.5 * m * r**2
            Ixx = Iyy = m * (3 * r**2 + h**2) / 12.0
            I_dh = np.diag([Ixx, Iyy, Izz])
        T = self.link_to_dh(i)
        com = T[:3, :3] @ self.com_dh[i] + T[:3, 3]
        R = T[:3, :3]
        return com, R @ I_dh @ R.T


def _tz(d: float) -> F64:
    T = np.eye(4)
    T[2, 3] = d
    return T


def _tx(a: float) -> F64:
    T = np.eye(4)
    T[0, 3] = a
    return T


def _rx(alpha: float) -> F64:
    c, s = np.cos(alpha), np.sin(alpha)
    T = np.eye(4)
    T[1, 1], T[1, 2], T[2, 1], T[2, 2] = c, -s, s, c
    return T


_DEG = np.pi / 180.0

UR10E = RobotDescription(
    name="ur10e",
    d=np.array([0.1807, 0.0, 0.0, 0.17415, 0.11985, 0.11655]),
    a=np.array([0.0, -0.6127, -0.57155, 0.0, 0.0, 0.0]),
    alpha=np.array([np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0]),
    # ur_description config/ur10e/joint_limits.yaml: the shoulder-lift link blocks the
    # elbow beyond ±π; the other joints turn ±2π.
    q_min=np.array([-2.0, -2.0, -1.0, -2.0, -2.0, -2.0]) * np.pi,
    q_max=np.array([2.0, 2.0, 1.0, 2.0, 2.0, 2.0]) * np.pi,
    v_max=np.array([120, 120, 180, 180, 180, 180]) * _DEG,
    a_max=np.array([150, 150, 150, 300, 300, 300]) * _DEG,
    tau_max=np.array([330.0, 330.0, 150.0, 56.0, 56.0, 56.0]),
    masses=np.array([7.369, 13.051, 3.989, 2.1, 1.98, 0.615]),
    com_dh=np.array(
        [
            [0.021, 0.000, 0.027],
            [0.380, 0.000, 0.158],
            [0.240, 0.000, 0.068],
            [0.000, 0.007, 0.018],
            [0.000, 0.007, 0.018],
            [0.000, 0.000, -0.026],
        ]
    ),
    radii=np.array([0.075, 0.06, 0.05, 0.046, 0.046, 0.045]),
)
"""Universal Robots UR10e (published DH, masses and centres of mass; joint ranges as UR's
ur_description gives them: elbow [-π, π], the other five joints [-2π, 2π])."""

JOINT_RANGES_SOURCE = "ur_description config/ur10e/joint_limits.yaml"
"""Where :data:`UR10E`'s joint ranges come from."""


def joint_ranges_comment(robot: RobotDescription) -> str:
    """An XML comment (ASCII) stating the joint ranges [rad] and where they come from."""
    r = ", ".join(
        f"{n} [{lo:.6g}, {hi:.6g}]"
        for n, lo, hi in zip(robot.joint_names, robot.q_min, robot.q_max, strict=True)
    )
    return f"  <!-- joint ranges [rad] ({JOINT_RANGES_SOURCE}): {r} -->"


class Capsule(NamedTuple):
    """A capsule (segment swept by a sphere) fixed to a link.

    Attributes:
        link: Link name (one of :data:`LINK_NAMES`).
        p0: Segment start (3,) in the link frame [m].
        p1: Segment end (3,) in the link frame [m].
        radius: Sphere radius [m].
    """

    link: str
    p0: F64
    p1: F64
    radius: float


def collision_capsules(robot: RobotDescription = UR10E) -> list[Capsule]:
    """Collision geometry of the arm as capsules in the link frames ``L_i``.

    The real arm's upper arm and forearm sit beside the DH lines (joint-axis offsets that
    cancel out in ``d4``); the capsules follow the real geometry so clearance is honest.
    Adjacent links overlap at the joints; a self-collision check should skip pairs of
    links that are at most two apart in the chain.

    Returns:
        Capsules for ``base`` and every moving link, in chain order.
    """
    d1, d4, d5, d6 = (float(robot.d[i]) for i in (0, 3, 4, 5))
    a2, a3 = float(robot.a[1]), float(robot.a[2])
    z_upper, z_fore = 0.176, 0.06  # joint-axis offsets of upper arm and forearm tubes
    spec: list[tuple[str, tuple[float, ...], tuple[float, ...], float]] = [
        ("base", (0, 0, 0.09), (0, 0, d1 - 0.08), 0.09),
        ("shoulder_link", (0, 0, -0.06), (0, 0, 0.03), 0.078),
        ("shoulder_link", (0, 0, 0), (0, -z_upper, 0), 0.078),
        ("upper_arm_link", (0, 0, z_upper), (a2, 0, z_upper), 0.065),
        ("upper_arm_link", (a2, 0, z_upper), (a2, 0, z_fore), 0.065),
        ("forearm_link", (0, 0, z_fore), (a3, 0, z_fore), 0.052),
        ("wrist_1_link", (0, 0, z_fore - d4), (0, 0, 0.02), 0.046),
        ("wrist_1_link", (0, 0, 0), (0, -(d5 - 0.03), 0), 0.046),
        ("wrist_2_link", (0, 0, -0.05), (0, 0, 0.0), 0.046),
        ("wrist_2_link", (0, 0, 0), (0, d6 - 0.05, 0), 0.046),
        ("wrist_3_link", (0, 0, -0.04), (0, 0, -0.012), 0.045),
    ]
    return [
        Capsule(link, np.array(p0, dtype=np.float64), np.array(p1, dtype=np.float64), r)
        for link, p0, p1, r in spec
    ]
