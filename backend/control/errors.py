"""Errors of the scan-execution (control) stage."""

from __future__ import annotations

from backend.core.errors import HullscanError, InvalidInputError


class ControlError(HullscanError):
    """Base class of the control stage's errors."""


class PlanFormatError(ControlError, InvalidInputError):
    """A plan handed to the scan controller is malformed (4xx at the API)."""


class ProtectiveStopError(ControlError):
    """The scan stopped protectively (force limit, contact lost, joint or speed limit).

    Attributes:
        reason: Machine-readable reason (``"over_force"``, ``"contact_lost"``,
            ``"joint_limit"``, ``"speed_limit"``, ``"coupling_failed"``).
    """

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason
