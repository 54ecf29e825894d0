"""Errors of the operator viewer."""

from __future__ import annotations

from backend.core.errors import HullscanError


class ViewerError(HullscanError):
    """Base of the viewer's errors."""


class ApiError(ViewerError):
    """A REST call failed; ``status`` is the HTTP status (``None`` when unreachable)."""

    def __init__(self, message: str, *, status: int | None = None) -> None:
        super().__init__(message)
        self.status = status


class RoiEditError(ViewerError):
    """An ROI edit that cannot be done (e.g. closing a polygon with fewer than 3 vertices)."""
