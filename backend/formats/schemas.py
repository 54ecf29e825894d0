"""The JSON Schemas of the document models, as written into ``docs/schemas/``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from .camera import CameraDocument
from .plan import PlanDocument, WaypointPlanDocument
from .roi import RoiDocument
from .stitch import StitchDocument

SCHEMAS: dict[str, type[BaseModel]] = {
    "plan.schema.json": PlanDocument,
    "plan-v1.schema.json": WaypointPlanDocument,
    "roi.schema.json": RoiDocument,
    "camera.schema.json": CameraDocument,
    "stitch.schema.json": StitchDocument,
}
"""File name in ``docs/schemas/`` → the model it is generated from."""


def schema_text(model: type[BaseModel]) -> str:
    """The model's JSON Schema as the file holds it (indented, sorted keys, final newline)."""
    schema: dict[str, Any] = model.model_json_schema()
    return json.dumps(schema, indent=2, sort_keys=True, ensure_ascii=False) + "\n"


def write_schemas(out_dir: str | Path) -> list[Path]:
    """Write every schema of :data:`SCHEMAS` into ``out_dir``; returns the paths written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, model in SCHEMAS.items():
        path = out / name
        path.write_text(schema_text(model), encoding="utf-8")
        paths.append(path)
    return paths
