"""Normal-force PI control with compliance in the dominant workspace axis (SPEC §5.6).

The measured contact force along tool z is held at the target by a PI law on the
velocity along tool z. As on the UR's force mode (thesis ch. 4.2.2), the compliant
motion is allowed only along the base axis that makes up most of tool z: the velocity
is put on that axis, scaled so its component along tool z is the PI output.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from backend.core.arrays import F64


@dataclass(frozen=True)
class ForceGains:
    """PI force-control parameters.

    Attributes:
        target_n: Normal force set-point [N] (SPEC: 50 N).
        kp_m_s_per_n: Proportional gain [m/s per N].
        ki_m_s2_per_n: Integral gain [m/s per N·s].
        max_speed_m_s: Limit of the compliant speed [m/s].
        integral_limit_n_s: Anti-windup bound of the error integral [N·s].
    """

    target_n: float = 50.0
    kp_m_s_per_n: float = 0.002
    ki_m_s2_per_n: float = 0.02
    max_speed_m_s: float = 0.05
    integral_limit_n_s: float = 2.0


@dataclass(frozen=True)
class PIState:
    """Integrator state: the error integral [N·s]."""

    integral_n_s: float = 0.0


def normal_force_n(wrench_tcp: ArrayLike) -> float:
    """Pressing force [N] (> 0 in contact) from a tcp-frame wrench (6,): ``−Fz``."""
    return -float(wrench_tcp[2])  # type: ignore[index,arg-type]


def pi_force_step(
    force_n: float, state: PIState, dt_s: float, gains: ForceGains
) -> tuple[float, PIState]:
    """One PI step: speed along tool z [m/s] (> 0 pushes into the part) and new state.

    Args:
        force_n: Measured pressing force [N].
        state: Integrator state.
        dt_s: Time since the last step [s].
        gains: Parameters.
    """
    err = gains.target_n - force_n
    lim = gains.integral_limit_n_s
    integral = min(max(state.integral_n_s + err * dt_s, -lim), lim)
    v = gains.kp_m_s_per_n * err + gains.ki_m_s2_per_n * integral
    v = min(max(v, -gains.max_speed_m_s), gains.max_speed_m_s)
    return v, PIState(integral)


def dominant_axis(z_tool_base: ArrayLike) -> int:
    """Index (0, 1, 2) of the base axis with the largest component of tool z."""
    a0, a1, a2 = (abs(x) for x in np.asarray(z_tool_base, dtype=np.float64).tolist())
    return 0 if a0 >= a1 and a0 >= a2 else (1 if a1 >= a2 else 2)


def compliant_velocity(speed_along_z_m_s: float, z_tool_base: ArrayLike) -> F64:
    """Base-frame velocity (3,) on the dominant axis whose tool-z component is the speed.

    Args:
        speed_along_z_m_s: Desired speed along tool z [m/s].
        z_tool_base: Tool z axis (3,) in the base frame (unit).
    """
    z = np.asarray(z_tool_base, dtype=np.float64)
    k = dominant_axis(z)
    v = [0.0, 0.0, 0.0]
    v[k] = speed_along_z_m_s / float(z[k])
    return np.array(v)
