"""Exceptions of the robot package."""

from __future__ import annotations

from backend.core.errors import HullscanError, InvalidInputError


class RobotError(HullscanError):
    """Base class of every error the robot package raises on purpose."""


class ToolCalibrationError(RobotError, InvalidInputError):
    """A tool calibration file is missing, malformed or physically inconsistent.

    ``field`` holds the dotted path of the offending entry (``"lasers.1.xyz"``).
    """


class UnknownFrameError(RobotError, InvalidInputError):
    """A frame name that the robot model does not define was requested."""
