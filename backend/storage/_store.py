"""A content-addressed file store: every blob is named by the sha256 of its bytes.

Layout under ``root``::

    root/
      ab/cd/abcd…(64 hex)   one file per artifact, read-only, named by its digest
      .tmp/                 uploads in progress: <host>-<pid>-<random>.part

A write streams into ``.tmp`` (same file system as the final place), is fsync'd, then
``os.replace``d onto its digest path, so a reader or a crash never sees half an artifact
under a digest name. Writing the same bytes twice stores them once (and marks the file as
written now, so :func:`backend.storage.remove_unreferenced` gives it the grace of a new one).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import secrets
import socket
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, BinaryIO

if TYPE_CHECKING:
    from backend.core.settings import Settings

from ._errors import ArtifactNotFoundError, ArtifactTooLargeError, InvalidDigestError

CHUNK_SIZE = 1 << 20
"""Bytes read or written at a time, in [B]."""

STALE_TEMP_AGE_S = 6 * 3600.0
"""A temp file untouched this long is abandoned even if its writer looks alive, in [s]."""

_DIGEST_RE = re.compile(r"[0-9a-f]{64}")
_HOST = re.sub(r"[^A-Za-z0-9_.]", "_", socket.gethostname())[:64] or "host"


@dataclass(frozen=True)
class ArtifactInfo:
    """What the store knows about a blob.

    Attributes:
        digest: sha256 of the bytes as 64 lowercase hex characters.
        size_bytes: Length of the blob in [B].
    """

    digest: str
    size_bytes: int


def validate_digest(digest: str) -> str:
    """Return ``digest`` if it is 64 lowercase hex characters, else raise.

    This is what keeps names like ``../x`` or ``/etc/passwd`` from ever reaching the file
    system.

    Raises:
        InvalidDigestError: It is not a lowercase sha256 hex digest.
    """
    if not isinstance(digest, str) or _DIGEST_RE.fullmatch(digest) is None:
        shown = repr(digest) if len(repr(digest)) <= 80 else repr(digest)[:77] + "..."
        raise InvalidDigestError(
            f"invalid artifact digest {shown}: expected a sha256 digest as exactly 64 "
            "lowercase hexadecimal characters [0-9a-f]",
            field="digest",
        )
    return digest


class ArtifactStore:
    """Content-addressed artifacts under one directory.

    Several processes (API, workers, CLI) may share one root on one host. Opening a store
    removes temp files left by writers that crashed: those whose process is gone, or that
    were untouched for :data:`STALE_TEMP_AGE_S`.

    Args:
        root: Directory of the store; created if missing.
        max_bytes: Default size limit of one artifact in [B] (``None``: unlimited).
    """

    def __init__(self, root: str | os.PathLike[str], *, max_bytes: int | None = None) -> None:
        self.root = Path(root)
        self.max_bytes = max_bytes
        self._tmp = self.root / ".tmp"
        self._tmp.mkdir(parents=True, exist_ok=True)
        self.removed_temp_files = self.clean_temp_files()

    @classmethod
    def from_settings(cls, settings: Settings | None = None) -> ArtifactStore:
        """The store at ``settings.artifact_dir`` limited to ``settings.max_upload_bytes``."""
        if settings is None:
            from backend.core.settings import get_settings

            settings = get_settings()
        return cls(settings.resolved_artifact_dir, max_bytes=settings.max_upload_bytes)

    def __repr__(self) -> str:
        return f"ArtifactStore({str(self.root)!r})"

    # -- naming -------------------------------------------------------------------------

    def path(self, digest: str) -> Path:
        """Where the artifact ``digest`` lives (whether or not it is stored yet)."""
        d = validate_digest(digest)
        return self.root / d[:2] / d[2:4] / d

    def exists(self, digest: str) -> bool:
        """Whether the artifact ``digest`` is stored."""
        return self.path(digest).is_file()

    def info(self, digest: str) -> ArtifactInfo:
        """Digest and size of a stored artifact.

        Raises:
            ArtifactNotFoundError: It is not stored.
        """
        try:
            return ArtifactInfo(digest, self.path(digest).stat().st_size)
        except FileNotFoundError:
            raise self._missing(digest) from None

    # -- writing ------------------------------------------------------------------------

    def put_stream(
        self, source: Iterable[bytes] | BinaryIO, *, max_bytes: int | None = None
    ) -> ArtifactInfo:
        """Store bytes from an iterable of chunks or a binary file object, streamed.

        At most one chunk is held in memory. If the source raises, or the limit is passed,
        the partial temp file is removed and nothing is stored.

        Args:
            source: An iterable of ``bytes`` chunks, or an object with ``read(n)``.
            max_bytes: Size limit in [B]; defaults to the store's ``max_bytes``.

        Returns:
            The stored artifact's digest and size.

        Raises:
            ArtifactTooLargeError: More than ``max_bytes`` bytes arrived.
        """
        limit = self.max_bytes if max_bytes is None else max_bytes
        chunks = _iter_source(source)
        hasher = hashlib.sha256()
        size = 0
        tmp = self._tmp / f"{_HOST}-{os.getpid()}-{secrets.token_hex(8)}.part"
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        try:
            with os.fdopen(fd, "wb") as out:
                for chunk in chunks:
                    if not chunk:
                        continue
                    size += len(chunk)
                    if limit is not None and size > limit:
                        raise ArtifactTooLargeError(
                            f"artifact exceeds the size limit of {limit} bytes; nothing was stored",
                            max_bytes=limit,
                        )
                    hasher.update(chunk)
                    out.write(chunk)
                out.flush()
                os.fsync(out.fileno())
            digest = hasher.hexdigest()
            final = self.path(digest)
            if final.is_file():
                try:
                    os.utime(final)  # written again now: not an old orphan (see discard)
                except FileNotFoundError:
                    pass  # discarded meanwhile: this copy takes its place
                except OSError:
                    tmp.unlink()  # another user's file: it is there all the same
                    return ArtifactInfo(digest, size)
                else:
                    tmp.unlink()
                    return ArtifactInfo(digest, size)
            final.parent.mkdir(parents=True, exist_ok=True)
            os.chmod(tmp, 0o444)
            os.replace(tmp, final)
            _fsync_dir(final.parent)
            return ArtifactInfo(digest, size)
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            raise

    def put_bytes(self, data: bytes, *, max_bytes: int | None = None) -> ArtifactInfo:
        """Store ``data``; see :meth:`put_stream`."""
        view = memoryview(data)
        return self.put_stream(
            (bytes(view[i : i + CHUNK_SIZE]) for i in range(0, len(view), CHUNK_SIZE)),
            max_bytes=max_bytes,
        )

    def put_file(
        self, path: str | os.PathLike[str], *, max_bytes: int | None = None
    ) -> ArtifactInfo:
        """Store a copy of the file at ``path``; see :meth:`put_stream`."""
        with open(path, "rb") as f:
            return self.put_stream(f, max_bytes=max_bytes)

    # -- reading ------------------------------------------------------------------------

    def open(self, digest: str) -> BinaryIO:
        """Open the artifact ``digest`` for binary reading (the caller closes it).

        Raises:
            InvalidDigestError: ``digest`` is not a sha256 hex digest.
            ArtifactNotFoundError: It is not stored.
        """
        try:
            return open(self.path(digest), "rb")  # the caller closes it
        except FileNotFoundError:
            raise self._missing(digest) from None

    def read_bytes(self, digest: str) -> bytes:
        """The whole artifact in memory (for small artifacts only)."""
        with self.open(digest) as f:
            return f.read()

    def iter_chunks(self, digest: str, chunk_size: int = CHUNK_SIZE) -> Iterator[bytes]:
        """Stream the artifact in chunks of at most ``chunk_size`` bytes.

        The file is opened before the first chunk is asked for, so a missing artifact raises
        :class:`ArtifactNotFoundError` at the call, not during iteration.
        """
        if chunk_size <= 0:
            raise ValueError(f"chunk_size must be positive, got {chunk_size}")
        f = self.open(digest)
        return _chunks_then_close(f, chunk_size)

    def verify(self, digest: str) -> bool:
        """Whether the stored bytes still hash to ``digest`` (detects disk corruption)."""
        hasher = hashlib.sha256()
        for chunk in self.iter_chunks(digest):
            hasher.update(chunk)
        return hasher.hexdigest() == digest

    # -- housekeeping -------------------------------------------------------------------

    def iter_stored(self) -> Iterator[tuple[str, float]]:
        """``(digest, modification time [s since the epoch])`` of every stored artifact, in
        no particular order (temp files and anything not named like an artifact are skipped)."""
        for first in self.root.iterdir():
            if len(first.name) != 2 or not first.is_dir():
                continue
            for second in first.iterdir():
                if len(second.name) != 2 or not second.is_dir():
                    continue
                for entry in second.iterdir():
                    name = entry.name
                    if _DIGEST_RE.fullmatch(name) and name[:4] == first.name + second.name:
                        with contextlib.suppress(FileNotFoundError):
                            yield name, entry.stat().st_mtime

    def discard(self, digest: str, *, written_before: float) -> bool:
        """Delete the artifact ``digest``'s file unless it was written (or written again, see
        :meth:`put_stream`) at or after ``written_before`` [s since the epoch]; whether it was
        deleted.

        The file is first moved aside, then its time is checked: a writer storing the same
        bytes meanwhile either touched it before the move (so it is put back) or finds it
        gone and stores its own copy. The caller makes sure no row references it
        (:func:`backend.storage.remove_unreferenced`).
        """
        path = self.path(digest)
        held = self._tmp / f"{_HOST}-{os.getpid()}-{secrets.token_hex(8)}.part"
        try:
            os.replace(path, held)
        except FileNotFoundError:
            return False
        if held.stat().st_mtime >= written_before:
            os.replace(held, path)  # the same bytes, whether or not a writer stored them anew
            return False
        held.unlink()
        return True

    def clean_temp_files(self, *, stale_after_s: float = STALE_TEMP_AGE_S) -> int:
        """Remove temp files of crashed writers; return how many were removed.

        A temp file is removed when it was written on this host by a process that no longer
        exists, or when it has not been modified for ``stale_after_s`` seconds.
        """
        removed = 0
        now = time.time()
        for entry in self._tmp.iterdir():
            if not entry.is_file():
                continue
            host, pid = _owner(entry.name)
            try:
                stale = now - entry.stat().st_mtime > stale_after_s
            except FileNotFoundError:
                continue  # its writer finished meanwhile
            dead = host == _HOST and pid is not None and not _pid_alive(pid)
            if stale or dead or host is None:
                with contextlib.suppress(FileNotFoundError):
                    entry.unlink()
                    removed += 1
        return removed

    def _missing(self, digest: str) -> ArtifactNotFoundError:
        # The message reaches API clients: it names the digest, not where the store lives.
        return ArtifactNotFoundError(f"artifact {digest} is not in the artifact store")


def _iter_source(source: Iterable[bytes] | BinaryIO) -> Iterator[bytes]:
    read = getattr(source, "read", None)
    if callable(read):
        while True:
            chunk = read(CHUNK_SIZE)
            if not chunk:
                return
            yield bytes(chunk)
    else:
        for chunk in source:
            if not isinstance(chunk, bytes | bytearray | memoryview):
                raise TypeError(f"artifact chunks must be bytes, got {type(chunk).__name__}")
            yield bytes(chunk)


def _chunks_then_close(f: BinaryIO, chunk_size: int) -> Iterator[bytes]:
    with f:
        while chunk := f.read(chunk_size):
            yield chunk


def _owner(name: str) -> tuple[str | None, int | None]:
    """Host and pid encoded in a temp file name ``<host>-<pid>-<random>.part``."""
    parts = name.rsplit("-", 2)
    if len(parts) != 3 or not parts[2].endswith(".part"):
        return None, None
    try:
        return parts[0], int(parts[1])
    except ValueError:
        return None, None


def _pid_alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # exists, owned by someone else
    return True


def _fsync_dir(path: Path) -> None:
    """Make a rename durable (best effort: some file systems cannot fsync a directory)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
