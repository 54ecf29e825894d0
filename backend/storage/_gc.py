"""Removing stored files that no row references (files a failed write left behind).

Every artifact a row refers to has a row in the ``artifacts`` table; a file in the store
without one is an orphan: a write whose database transaction failed after its bytes were
stored. The store cannot see the database, so the caller says which digests are referenced.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Collection, Iterator
from dataclasses import dataclass, field

from ._store import ArtifactStore

DEFAULT_GRACE_S = 24 * 3600.0
"""How old an unreferenced file must be before it is removed, in [s]: longer than any write
takes from storing its bytes to committing its row."""
BATCH = 500
"""Digests asked about at once."""


@dataclass
class GcReport:
    """What :func:`remove_unreferenced` found.

    Attributes:
        scanned: Files looked at.
        removed: Digests of the orphans removed (or, in a dry run, that would be).
        kept_recent: Orphans left because they are younger than the grace period.
    """

    scanned: int = 0
    removed: list[str] = field(default_factory=list)
    kept_recent: int = 0


def _batches(store: ArtifactStore) -> Iterator[list[tuple[str, float]]]:
    batch: list[tuple[str, float]] = []
    for item in store.iter_stored():
        batch.append(item)
        if len(batch) >= BATCH:
            yield batch
            batch = []
    if batch:
        yield batch


def remove_unreferenced(
    store: ArtifactStore,
    referenced: Callable[[list[str]], Collection[str]],
    *,
    older_than_s: float = DEFAULT_GRACE_S,
    dry_run: bool = False,
    now: float | None = None,
) -> GcReport:
    """Delete the files of ``store`` that no row references and that are older than
    ``older_than_s``.

    Args:
        store: The artifact store.
        referenced: Given digests, those a row references (the ``artifacts`` rows among
            them); called with at most :data:`BATCH` digests at a time.
        older_than_s: Grace period [s]: a younger file may belong to a write still under
            way, whose row is not committed yet.
        dry_run: Only report what would be removed.
        now: The current time [s since the epoch] (for tests).

    Raises:
        ValueError: ``older_than_s`` is negative.
    """
    if older_than_s < 0:
        raise ValueError(f"older_than_s must be >= 0, got {older_than_s}")
    cutoff = (time.time() if now is None else now) - older_than_s
    report = GcReport()
    for batch in _batches(store):
        report.scanned += len(batch)
        known = set(referenced([digest for digest, _ in batch]))
        for digest, mtime in batch:
            if digest in known:
                continue
            if mtime >= cutoff:
                report.kept_recent += 1
            elif dry_run or store.discard(digest, written_before=cutoff):
                report.removed.append(digest)
    return report
