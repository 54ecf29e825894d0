"""Plausibility filter of laser-plane normals, and the hold-or-fall-back rule (SPEC §5.6).

The surface normal under the probe turns slowly along the path (curvature × speed × period:
~0.01° per 2 ms period on the hull at 30 mm/s), while a beam grazing a hole's rim or edge
jumps by degrees between periods. A reading is accepted when its base-frame normal is
within ``jump_rad`` of the last accepted one; a different normal is accepted only once
``confirm`` consecutive readings agree with each other (a real change, e.g. after a
hold). Otherwise the reading counts as missing, and the orientation is held.

Holding a fixed orientation is right for short dropouts; on a curved part a long one lets
the tool drift off the normal until every beam leaves its window for good. So while
holding, once the tool axis is more than ``fallback_rad`` from the plan's tool axis at the
current waypoint, the correction steers toward the planned axis instead (the planner's
normal estimate from the capture).
"""

from __future__ import annotations

import math

from backend.core.arrays import F64


def angle_between(a: F64, b: F64) -> float:
    """Angle [rad] between two unit 3-vectors."""
    c = float(a[0] * b[0] + a[1] * b[1] + a[2] * b[2])
    return math.acos(min(max(c, -1.0), 1.0))


class LaserPlaneFilter:
    """Accepts plausible laser-plane normals (see the module docstring).

    Args:
        jump_rad: Largest change from the last accepted normal in one reading [rad].
        confirm: Consecutive agreeing readings that make a new normal accepted.
    """

    def __init__(self, jump_rad: float = math.radians(1.0), confirm: int = 5) -> None:
        self.jump_rad = float(jump_rad)
        self.confirm = int(confirm)
        self.last: F64 | None = None
        self._cand: F64 | None = None
        self._count = 0

    def reset(self) -> None:
        """Forget the history (e.g. before coupling at a new place)."""
        self.last, self._cand, self._count = None, None, 0

    def accept(self, normal_base: F64) -> bool:
        """Whether the reading's outward normal (3,) in the base frame is plausible."""
        if self.last is None or angle_between(normal_base, self.last) <= self.jump_rad:
            self.last = normal_base
            self._cand, self._count = None, 0
            return True
        if self._cand is not None and angle_between(normal_base, self._cand) <= self.jump_rad:
            self._count += 1
        else:
            self._count = 1
        self._cand = normal_base
        if self._count >= self.confirm:
            self.last = normal_base
            self._cand, self._count = None, 0
            return True
        return False
