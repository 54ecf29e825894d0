"""Errors of the reconstruction stage."""

from __future__ import annotations

from backend.core.errors import HullscanError


class ReconstructionError(HullscanError):
    """Base class of the reconstruction stage's errors (too few points, empty maps ...)."""
