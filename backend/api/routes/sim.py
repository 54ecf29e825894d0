"""The cell's scenes (captures from it go through ``/captures/simulate``)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from ..deps import ServicesDep

router = APIRouter(prefix="/sim", tags=["simulator"])


@router.get("/scenes")
def list_scenes(services: ServicesDep) -> dict[str, Any]:
    """The cell's scene names with their part kind and station counts."""
    cell = services.cell
    data = []
    for name in cell.scenes():
        info = cell.scene_info(name)
        data.append({"name": info.name, "part": info.part, "stations": info.stations})
    return {"data": data, "count": len(data)}
