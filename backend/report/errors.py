"""Errors raised while building an inspection report."""

from __future__ import annotations

from backend.core.errors import InvalidInputError


class ReportError(InvalidInputError):
    """A report cannot be built from what was given: the scan directory is missing, lacks a
    file every report shows (summary.json), or holds a file that is not what its name says."""
