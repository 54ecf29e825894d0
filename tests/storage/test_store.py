"""The content-addressed artifact store."""

from __future__ import annotations

import hashlib
import io
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from backend.core.errors import InvalidInputError, NotFoundError
from backend.storage import (
    ArtifactInfo,
    ArtifactNotFoundError,
    ArtifactStore,
    ArtifactTooLargeError,
    InvalidDigestError,
    StorageError,
    _store,
)


def _files(root: Path) -> list[Path]:
    return sorted(p for p in root.rglob("*") if p.is_file())


def _blob(n: int, seed: int = 0) -> bytes:
    out = bytearray()
    block = hashlib.sha256(str(seed).encode()).digest()
    while len(out) < n:
        block = hashlib.sha256(block).digest()
        out += block
    return bytes(out[:n])


@pytest.fixture
def store(tmp_path: Path) -> ArtifactStore:
    return ArtifactStore(tmp_path / "artifacts")


def test_round_trip_bytes_and_layout(store: ArtifactStore) -> None:
    data = _blob(3 * (1 << 20) + 17)  # several chunks and a ragged end
    info = store.put_bytes(data)
    digest = hashlib.sha256(data).hexdigest()
    assert info == ArtifactInfo(digest, len(data))
    assert store.path(digest) == store.root / digest[:2] / digest[2:4] / digest
    assert store.exists(digest)
    assert store.path(digest).read_bytes() == data
    with store.open(digest) as f:
        assert f.read() == data
    chunks = list(store.iter_chunks(digest, 1000))
    assert all(len(c) <= 1000 for c in chunks)
    assert b"".join(chunks) == data
    assert store.info(digest) == info
    assert store.verify(digest)
    # Only the artifact itself is left: no temp files.
    assert _files(store.root) == [store.path(digest)]


def test_put_stream_from_chunks_fileobj_and_file(store: ArtifactStore, tmp_path: Path) -> None:
    data = _blob(100_000, seed=1)
    a = store.put_stream([data[:10], b"", data[10:70_000], data[70_000:]])
    b = store.put_stream(io.BytesIO(data))
    src = tmp_path / "src.bin"
    src.write_bytes(data)
    c = store.put_file(src)
    assert a == b == c
    assert a.digest == hashlib.sha256(data).hexdigest()


def test_put_is_idempotent(store: ArtifactStore) -> None:
    first = store.put_bytes(b"hello artifact")
    before = store.path(first.digest).stat()
    second = store.put_bytes(b"hello artifact")
    assert first == second
    after = store.path(first.digest).stat()
    assert after.st_ino == before.st_ino  # not rewritten, only marked as written now (gc)
    assert after.st_mtime_ns >= before.st_mtime_ns
    assert len(_files(store.root)) == 1


def test_empty_artifact(store: ArtifactStore) -> None:
    info = store.put_bytes(b"")
    assert info == ArtifactInfo(hashlib.sha256(b"").hexdigest(), 0)
    assert store.read_bytes(info.digest) == b""


def test_distinct_content_distinct_paths(store: ArtifactStore) -> None:
    a = store.put_bytes(b"a")
    b = store.put_bytes(b"b")
    assert a.digest != b.digest
    assert store.read_bytes(a.digest) == b"a"
    assert store.read_bytes(b.digest) == b"b"


def test_over_limit_rejected_and_nothing_left(store: ArtifactStore) -> None:
    data = _blob(5000)
    with pytest.raises(ArtifactTooLargeError, match="size limit of 4096 bytes") as err:
        store.put_stream(iter([data[:3000], data[3000:]]), max_bytes=4096)
    assert err.value.max_bytes == 4096
    assert isinstance(err.value, StorageError)
    assert isinstance(err.value, InvalidInputError)
    assert _files(store.root) == []
    assert not store.exists(hashlib.sha256(data).hexdigest())
    # Exactly at the limit is fine.
    assert store.put_bytes(data[:4096], max_bytes=4096).size_bytes == 4096


def test_store_default_limit(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path, max_bytes=10)
    with pytest.raises(ArtifactTooLargeError):
        store.put_bytes(b"x" * 11)
    assert store.put_bytes(b"x" * 11, max_bytes=11).size_bytes == 11


@pytest.mark.parametrize(
    "name",
    [
        "../x",
        "../" + "a" * 61,
        "/etc/passwd",
        "/" + "a" * 63,
        "a" * 63,
        "a" * 65,
        "A" * 64,
        "ab" * 31 + "AB",
        "g" * 64,
        "",
        "a" * 62 + "/.",
        "a" * 63 + "\n",
    ],
)
def test_bad_digests_rejected(store: ArtifactStore, name: str) -> None:
    for call in (store.path, store.exists, store.open, store.info, store.iter_chunks):
        with pytest.raises(InvalidDigestError, match="64 lowercase hexadecimal"):
            call(name)


def test_missing_artifact(store: ArtifactStore) -> None:
    digest = "0" * 64
    assert not store.exists(digest)
    with pytest.raises(ArtifactNotFoundError, match=digest) as err:
        store.open(digest)
    assert isinstance(err.value, NotFoundError)
    with pytest.raises(ArtifactNotFoundError):
        store.iter_chunks(digest)


def test_crash_mid_write_leaves_nothing(store: ArtifactStore) -> None:
    data = _blob(2 * (1 << 20))

    class SimulatedCrashError(RuntimeError):
        pass

    def chunks() -> Iterator[bytes]:
        yield data[: 1 << 20]
        yield data[1 << 20 : (1 << 20) + 5]
        raise SimulatedCrashError("connection dropped")

    with pytest.raises(SimulatedCrashError):
        store.put_stream(chunks())
    assert _files(store.root) == []
    assert not store.exists(hashlib.sha256(data).hexdigest())
    assert not store.exists(hashlib.sha256(data[: (1 << 20) + 5]).hexdigest())


def test_non_bytes_chunk_rejected(store: ArtifactStore) -> None:
    with pytest.raises(TypeError, match="must be bytes"):
        store.put_stream(["text"])  # type: ignore[list-item]
    assert _files(store.root) == []


def _dead_pid() -> int:
    proc = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, check=True
    )
    return int(proc.stdout)


def test_leftover_temp_files_cleaned_on_open(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path)
    kept = store.put_bytes(b"keep me")
    host = _store._HOST
    dead = store.root / ".tmp" / f"{host}-{_dead_pid()}-00ff.part"
    dead.write_bytes(b"half an artifact")
    live = store.root / ".tmp" / f"{host}-{os.getpid()}-11ee.part"
    live.write_bytes(b"being written right now")
    old = store.root / ".tmp" / "otherhost-1-22dd.part"
    old.write_bytes(b"abandoned long ago")
    os.utime(old, (0, 0))

    reopened = ArtifactStore(tmp_path)
    assert reopened.removed_temp_files == 2
    assert not dead.exists()
    assert not old.exists()
    assert live.exists()  # a writer that is still running keeps its temp file
    assert reopened.read_bytes(kept.digest) == b"keep me"


def test_artifact_files_are_read_only(store: ArtifactStore) -> None:
    info = store.put_bytes(b"immutable")
    assert store.path(info.digest).stat().st_mode & 0o222 == 0


def test_from_settings(tmp_path: Path) -> None:
    from backend.core.settings import Settings

    store = ArtifactStore.from_settings(Settings(data_dir=tmp_path, max_upload_bytes=8))
    assert store.root == tmp_path / "artifacts"
    with pytest.raises(ArtifactTooLargeError, match="8 bytes"):
        store.put_bytes(b"123456789")
