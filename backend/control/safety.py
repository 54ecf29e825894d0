"""Protective-stop conditions of the contact scan (SPEC §5.6)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from backend.robot import UR10E, RobotDescription


@dataclass(frozen=True)
class SafetyLimits:
    """When the scan stops protectively.

    Attributes:
        max_force_n: Pressing force above which the scan stops [N].
        contact_force_n: Force below which the probe counts as out of contact [N].
        contact_lost_timeout_s: How long contact may be lost before stopping [s].
        joint_margin_rad: Stop this close to a joint range limit [rad].
        joint_speed_fraction: Stop when a joint speed exceeds this fraction of its limit.
        max_tcp_speed_m_s: Stop above this tcp speed [m/s].
        retract_m: Retract distance along the surface normal after a stop [m].
        retract_speed_m_s: Retract speed [m/s].
    """

    max_force_n: float = 150.0
    contact_force_n: float = 5.0
    contact_lost_timeout_s: float = 0.5
    joint_margin_rad: float = 0.02
    joint_speed_fraction: float = 0.98
    max_tcp_speed_m_s: float = 0.25
    retract_m: float = 0.05
    retract_speed_m_s: float = 0.05


_BOUNDS: dict[
    tuple[int, float], tuple[RobotDescription, list[float], list[float], list[float]]
] = {}


def _bounds(robot: RobotDescription, margin: float) -> tuple[list[float], list[float], list[float]]:
    """Joint position bounds shrunk by ``margin`` and the speed limits, as floats (cached:
    the limits are checked every control period; the entry holds the robot, so its id
    cannot be reused while cached)."""
    key = (id(robot), margin)
    b = _BOUNDS.get(key)
    if b is None or b[0] is not robot:
        b = _BOUNDS[key] = (
            robot,
            (np.asarray(robot.q_min, dtype=np.float64) + margin).tolist(),
            (np.asarray(robot.q_max, dtype=np.float64) - margin).tolist(),
            np.asarray(robot.v_max, dtype=np.float64).tolist(),
        )
    return b[1], b[2], b[3]


def check_limits(
    *,
    force_n: float,
    q: ArrayLike,
    qd: ArrayLike,
    tcp_speed_m_s: float,
    lost_for_s: float,
    limits: SafetyLimits,
    robot: RobotDescription = UR10E,
) -> tuple[str, str] | None:
    """The first violated condition as ``(reason, message)``, or None.

    Args:
        force_n: Pressing force [N].
        q: Joint positions (6,) [rad].
        qd: Joint velocities (6,) [rad/s].
        tcp_speed_m_s: Linear tcp speed [m/s].
        lost_for_s: Time the probe has been out of contact [s] (0 while in contact).
        limits: Thresholds.
        robot: Joint limits.
    """
    if force_n > limits.max_force_n:
        return "over_force", f"force {force_n:.1f} N above the limit {limits.max_force_n:g} N"
    if lost_for_s > limits.contact_lost_timeout_s:
        return (
            "contact_lost",
            f"contact lost for {lost_for_s:.3f} s (timeout {limits.contact_lost_timeout_s:g} s)",
        )
    lo, hi, vmax = _bounds(robot, limits.joint_margin_rad)
    for j, x in enumerate(np.asarray(q, dtype=np.float64).tolist()):
        if x < lo[j] or x > hi[j]:
            return (
                "joint_limit",
                f"joint {j} at {x:.3f} rad is within {limits.joint_margin_rad} rad of its limit",
            )
    qd_list = np.asarray(qd, dtype=np.float64).tolist()
    ratio = [abs(v) / m for v, m in zip(qd_list, vmax, strict=True)]
    worst = max(ratio)
    if worst > limits.joint_speed_fraction:
        j = ratio.index(worst)
        return "speed_limit", f"joint {j} speed at {worst:.0%} of its limit"
    if tcp_speed_m_s > limits.max_tcp_speed_m_s:
        return (
            "speed_limit",
            f"tcp speed {tcp_speed_m_s:.3f} m/s above {limits.max_tcp_speed_m_s:g} m/s",
        )
    return None
