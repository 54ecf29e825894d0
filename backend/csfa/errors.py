"""Exceptions of the CSFA package."""

from __future__ import annotations

from backend.core.errors import HullscanError, InvalidInputError


class CsfaError(HullscanError):
    """Base class of every error the CSFA package raises on purpose."""


class CsfaInputError(CsfaError, InvalidInputError):
    """A CSFA input is invalid: spacing, curvature, stand-off, a start point off the part or
    out of reach."""
