"""Buffered, position-triggered UT acquisition (how an encoder-triggered digitiser works).

A probe that offers ``trigger()`` latches a shot at the instant it is called (the pose and
contact of that control period) into an acquisition buffer; ``collect()`` reads every
latched A-scan back in trigger order. The scan loop triggers on travel and reads the
buffer once at the end, so A-scan synthesis/transfer does not load the 500 Hz loop. A
probe with only ``fire()`` (``backend.hardware.UltrasonicProbe``) is fired synchronously.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from backend.hardware import AScan


@runtime_checkable
class TriggeredProbe(Protocol):
    """A UT probe with a trigger input and an acquisition buffer."""

    def trigger(self) -> None:
        """Latch one shot at the current pose."""
        ...

    def collect(self) -> list[AScan]:
        """Every latched A-scan since the last call, in trigger order (clears the buffer)."""
        ...
