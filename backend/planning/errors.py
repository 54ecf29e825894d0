"""Exceptions of the planning package."""

from __future__ import annotations

from backend.core.errors import HullscanError, InvalidInputError


class PlanningError(HullscanError):
    """Base class of every error the planning package raises on purpose."""


class PlanInputError(PlanningError, InvalidInputError):
    """A planning option or input is invalid (spacing, step, strategy, empty region)."""


class NoPlanError(PlanningError):
    """No collision-free plan exists (every waypoint rejected, approach not found)."""
