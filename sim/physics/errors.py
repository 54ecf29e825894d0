"""Errors raised by the physics cell."""

from __future__ import annotations

from sim.errors import SimError


class PhysicsError(SimError):
    """Base class of every error the MuJoCo cell raises on purpose."""
