"""Errors of the artifact store."""

from __future__ import annotations

from backend.core.errors import HullscanError, InvalidInputError, NotFoundError


class StorageError(HullscanError):
    """Base of every error the artifact store raises on purpose."""


class InvalidDigestError(StorageError, InvalidInputError):
    """A name that is not a sha256 digest (64 lowercase hex characters) was given."""


class ArtifactNotFoundError(StorageError, NotFoundError):
    """No artifact with the given digest is stored."""


class ArtifactTooLargeError(StorageError, InvalidInputError):
    """An upload exceeded the size limit; nothing was stored (HTTP 413).

    Attributes:
        max_bytes: The limit that was exceeded, in bytes.
    """

    def __init__(self, message: str, *, max_bytes: int) -> None:
        super().__init__(message)
        self.max_bytes = max_bytes
