"""Errors raised by the persistence layer.

``DbError`` is the package's base. The not-found and conflict errors also derive from
:class:`backend.core.errors.NotFoundError` / :class:`~backend.core.errors.ConflictError`, so
the API maps them to 404 / 409 without knowing about the database.
"""

from __future__ import annotations

from backend.core.errors import ConflictError, HullscanError, InvalidInputError, NotFoundError


class DbError(HullscanError):
    """Base of every error the database layer raises on purpose."""


class RecordNotFoundError(DbError, NotFoundError):
    """A row that was asked for by id (or QR payload, digest ...) does not exist."""


class RecordConflictError(DbError, ConflictError):
    """A write would break a uniqueness rule or the state of an existing row."""


class InvalidRecordError(DbError, InvalidInputError):
    """A value handed to a CRUD function is malformed (bad 4×4 pose, wrong digest ...)."""
