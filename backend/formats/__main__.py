"""``python -m backend.formats [DIR]``: regenerate the JSON Schemas (default docs/schemas)."""

from __future__ import annotations

import sys
from pathlib import Path

from .schemas import write_schemas


def main(argv: list[str]) -> None:
    """Write the schemas into ``argv[0]`` or the repository's ``docs/schemas``."""
    out = Path(argv[0]) if argv else Path(__file__).resolve().parents[2] / "docs" / "schemas"
    for path in write_schemas(out):
        print(path)


if __name__ == "__main__":
    main(sys.argv[1:])
