"""Errors raised by the NDT data stage."""

from __future__ import annotations

from backend.core.errors import InvalidInputError


class NdtError(InvalidInputError):
    """Base class of the NDT stage's errors.

    They all describe unusable input (array shapes, gate bounds, cell sizes), so the
    API answers them with a 4xx problem document.
    """


class NdeExportError(NdtError):
    """A scan directory cannot be exported to Open NDE: it is missing, has no A-scans,
    lacks a file the export needs, or holds arrays whose shapes disagree."""
