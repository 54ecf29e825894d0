"""Fault injection for the simulated cell: blocked lasers and a force spike.

:class:`Faults` says what to inject; :func:`sim.cell.build_cell` wraps the cell's robot
in :class:`FaultyRobot` (the measured wrench carries the spike) and its laser array in
:class:`BlockedLasers` (some beams never return).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from backend.hardware import LaserArray, LaserReading, RobotState

from .physics import SimRobot


@dataclass(frozen=True)
class Faults:
    """Injected faults.

    Attributes:
        blocked_lasers: Indices of lasers that never return a distance.
        force_spike: ``(t_start_s, duration_s, extra_force_n)``: the measured pressing
            force is raised by ``extra_force_n`` over that window of controller time.
    """

    blocked_lasers: tuple[int, ...] = ()
    force_spike: tuple[float, float, float] | None = None


class FaultyRobot:
    """A Robot whose measured wrench carries an injected force spike.

    Everything else (``pose_fn``, ``add_sync_callback``, ``reset`` …) is the inner robot's.

    Args:
        inner: The MuJoCo robot to wrap.
        spike: ``(t_start_s, duration_s, extra_force_n)``.
    """

    def __init__(self, inner: SimRobot, spike: tuple[float, float, float]) -> None:
        self.inner = inner
        self.spike = spike

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    @property
    def control_period_s(self) -> float:
        """Control period [s] (the inner robot's)."""
        return float(self.inner.control_period_s)

    def _patch(self, s: RobotState) -> RobotState:
        t0, dur, extra = self.spike
        if not t0 <= s.t_s < t0 + dur:
            return s
        w = s.wrench_tcp.copy()
        w[2] -= extra
        return RobotState(s.t_s, s.q, s.qd, s.T_base_tcp, w)

    def state(self) -> RobotState:
        return self._patch(self.inner.state())

    def command_joint_positions(self, q: NDArray[np.float64]) -> None:
        self.inner.command_joint_positions(q)

    def command_joint_velocities(self, qd: NDArray[np.float64]) -> None:
        self.inner.command_joint_velocities(qd)

    def command_tcp_velocity(self, twist_base: NDArray[np.float64]) -> None:
        self.inner.command_tcp_velocity(twist_base)

    def stop(self) -> None:
        self.inner.stop()

    def sync(self) -> RobotState:
        return self._patch(self.inner.sync())


class BlockedLasers:
    """A LaserArray with some beams blocked (they return NaN).

    Args:
        inner: The laser array to wrap.
        blocked: Indices of the beams that never return.
    """

    def __init__(self, inner: LaserArray, blocked: tuple[int, ...]) -> None:
        self.inner = inner
        self.blocked = np.asarray(blocked, dtype=np.int64)

    def read(self) -> LaserReading:
        r = self.inner.read()
        d = r.distances_m.copy()
        p = r.points_tcp.copy()
        d[self.blocked] = np.nan
        p[self.blocked] = np.nan
        return LaserReading(distances_m=d, points_tcp=p)


__all__ = ["BlockedLasers", "Faults", "FaultyRobot"]
