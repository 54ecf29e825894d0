"""Errors raised by the simulated cell."""

from __future__ import annotations

from backend.core.errors import HullscanError, InvalidInputError


class SimError(HullscanError):
    """Base class of every error the simulator raises on purpose."""


class SceneError(SimError, InvalidInputError):
    """A scene file or scene value is invalid; ``field`` names the dotted path that was wrong."""
