"""Files a job wrote, stored and registered as artifacts in one session."""

from __future__ import annotations

from pathlib import Path

from sqlalchemy.orm import Session

from backend.storage import ArtifactStore

MEDIA_TYPES = {
    ".npz": "application/x-npz",
    ".png": "image/png",
    ".json": "application/json",
    ".ply": "application/x-ply",
    ".glb": "model/gltf-binary",
}
"""Media type by file suffix; others are ``application/octet-stream``."""


def store_files(session: Session, store: ArtifactStore, files: dict[str, Path]) -> dict[str, str]:
    """Put every file (name → path) into the store and register it in ``session`` (not
    committed: the caller commits it with the rows that name the files); name → digest."""
    from backend.db import crud

    digests: dict[str, str] = {}
    for name, path in files.items():
        info = store.put_file(path)
        crud.register_artifact(
            session,
            info=info,
            media_type=MEDIA_TYPES.get(Path(name).suffix, "application/octet-stream"),
            original_name=name,
        )
        digests[name] = info.digest
    return digests
