"""Where job kinds come from: the modules that define them with ``@job_kind``.

Add a module here when it defines new kinds (``backend.planning.jobs`` ...). API processes,
inline worker processes and dramatiq workers all call :func:`load_kinds` at start, so every
process knows the same kinds.
"""

from __future__ import annotations

import importlib

from .registry import JobKind, registered_kinds

KIND_MODULES: tuple[str, ...] = (
    "backend.jobs.selftest",
    "backend.jobs.kinds_sim",
    "backend.jobs.kinds_plan",
    "backend.jobs.kinds_scan",
    "backend.jobs.kinds_tap",
    "backend.jobs.kinds_csfa",
    "backend.jobs.kinds_ndt",
    "backend.jobs.kinds_stitch",
    "backend.jobs.kinds_hull",
)
"""Dotted module names imported by :func:`load_kinds`."""


def load_kinds(modules: tuple[str, ...] = KIND_MODULES) -> list[JobKind]:
    """Import the kind-defining modules and return every registered kind.

    Args:
        modules: Dotted module names; importing one registers its kinds.
    """
    for name in modules:
        importlib.import_module(name)
    return registered_kinds()
