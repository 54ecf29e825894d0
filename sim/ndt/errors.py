"""Errors raised by the simulated NDT sensors."""

from __future__ import annotations

from backend.core.errors import InvalidInputError


class NdtSimError(InvalidInputError):
    """A simulated UT or tap-test model got inputs it cannot use.

    Every error here is a caller's mistake (a shape, a range, a frequency), so it
    derives from :class:`~backend.core.errors.InvalidInputError` (HTTP 4xx).
    """
