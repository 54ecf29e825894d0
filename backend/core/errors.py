"""The root of hullscan's exception hierarchy.

Each package defines one base exception deriving from :class:`HullscanError`
(``PlanningError``, ``StorageError``, ``SimError`` ...). Messages say what was
wrong and what is allowed, so the API can hand them to the user unchanged.
"""

from __future__ import annotations


class HullscanError(Exception):
    """Base class of every error hullscan raises on purpose.

    Attributes:
        field: Optional dotted path of the input field that was wrong
            (``"params.spacing"``); the API reports it in the problem document.
    """

    def __init__(self, message: str, *, field: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.field = field


class InvalidInputError(HullscanError):
    """The caller supplied something malformed; maps to HTTP 422/400."""


class NotFoundError(HullscanError):
    """A named resource does not exist; maps to HTTP 404."""


class ConflictError(HullscanError):
    """The request conflicts with the resource's state; maps to HTTP 409."""
