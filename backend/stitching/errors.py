"""Exceptions of the stitching package."""

from __future__ import annotations

from backend.core.errors import HullscanError, InvalidInputError


class StitchingError(HullscanError):
    """Base class of every error the stitching package raises on purpose."""


class MarkerPoseError(StitchingError, InvalidInputError):
    """A code's pose cannot be estimated from what was given (corners, depth, size)."""
