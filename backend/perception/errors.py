"""Exceptions of the perception package."""

from __future__ import annotations

from backend.core.errors import HullscanError, InvalidInputError


class PerceptionError(HullscanError):
    """Base class of every error the perception package raises on purpose."""


class RoiError(PerceptionError, InvalidInputError):
    """A region of interest is malformed; ``field`` names the offending entry."""


class LocateError(PerceptionError):
    """The part could not be found in a capture (no cluster, empty difference map)."""
