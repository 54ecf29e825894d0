"""`hullscan run` and `hullscan worker`: the long-running processes."""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    """Attach the server commands to the root app."""
