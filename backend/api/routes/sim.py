"""The simulated cell: which scenes exist (captures from it go through ``/captures/simulate``)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

router = APIRouter(prefix="/sim", tags=["simulator"])


@router.get("/scenes")
def list_scenes() -> dict[str, Any]:
    """Built-in scene names with their station counts."""
    from sim.scene import list_builtin_scenes, load_scene

    data = []
    for name in list_builtin_scenes():
        scene = load_scene(name)
        data.append({"name": name, "part": scene.part.kind, "stations": len(scene.stations)})
    return {"data": data, "count": len(data)}
