"""Generated planning cases on disk, so a rerun of the suite plans and judges without redrawing.

A case directory holds ``case.json`` (scene, region, draw, refusals, truth metadata),
``truth.npz`` (the region's truth arrays) and the capture (``sim.capture.write_capture``:
the depth stored in 0.1 mm units, what the planner reads anyway). :func:`fingerprint` hashes
every source file the generator and the ground truth depend on and the versions of the
libraries that shape them; a store keyed by it never serves a case another generator made.
"""

from __future__ import annotations

import hashlib
import json
from importlib import metadata
from pathlib import Path

import numpy as np

from backend.perception import Roi

from .capture import read_capture, write_capture
from .plan_audit import RegionTruth
from .region_draw import RegionDraw
from .scene import scene_from_dict
from .scenegen import Case, CheckerFactory, default_checker
from .world import build_world

ROOT = Path(__file__).resolve().parents[1]
SOURCES = (
    "sim",
    "backend/robot",
    "backend/core",
    "backend/perception",
    "backend/planning/geometry.py",
)
"""Source trees whose code decides a generated case and its truth."""
LIBRARIES = ("numpy", "scipy", "open3d", "trimesh", "coal", "python-fcl", "opencv-python-headless")


def fingerprint() -> str:
    """SHA-256 (hex) of the sources in :data:`SOURCES` and the versions of :data:`LIBRARIES`."""
    h = hashlib.sha256()
    for src in SOURCES:
        p = ROOT / src
        files = sorted(p.rglob("*")) if p.is_dir() else [p]
        for f in files:
            if f.is_file() and f.suffix in (".py", ".yaml", ".json"):
                h.update(str(f.relative_to(ROOT)).encode())
                h.update(f.read_bytes())
    for lib in LIBRARIES:
        try:
            h.update(f"{lib}=={metadata.version(lib)}".encode())
        except metadata.PackageNotFoundError:
            h.update(f"{lib}: absent".encode())
    return h.hexdigest()


def save_case(case: Case, directory: str | Path) -> Path:
    """Write a case into ``directory`` (created); returns it."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    write_capture(case.capture, d / "capture")
    t = case.truth
    np.savez(
        d / "truth.npz",
        points=t.points,
        normals=t.normals,
        pixels=t.pixels,
        depth_missing=t.depth_missing,
        reachable=t.reachable,
        q_reach=t.q_reach,
    )
    r = case.region
    doc = {
        "name": case.name,
        "scene": case.scene.model_dump(mode="json", exclude_none=True, exclude={"source_dir"}),
        "region": {
            "polygons": [p.tolist() for p in r.roi.polygons],
            "shape": r.shape,
            "n_holes": r.n_holes,
            "size": r.size,
            "part_share": r.part_share,
            "visible_share": r.visible_share,
        },
        "truth": {"stride_px": t.stride_px, "margin_m": t.margin_m, "part_area_px": t.part_area_px},
        "draw": case.draw,
        "rejected": list(case.rejected),
    }
    (d / "case.json").write_text(json.dumps(doc, default=float))
    return d


def load_case(directory: str | Path, *, checker: CheckerFactory = default_checker) -> Case:
    """Read a case written by :func:`save_case`; the world and its checker are rebuilt."""
    d = Path(directory)
    doc = json.loads((d / "case.json").read_text())
    scene = scene_from_dict(doc["scene"])
    world = build_world(scene)
    g = doc["region"]
    region = RegionDraw(
        Roi(tuple(np.asarray(p, dtype=np.float64) for p in g["polygons"])),
        g["shape"],
        int(g["n_holes"]),
        float(g["size"]),
        float(g["part_share"]),
        float(g["visible_share"]),
    )
    z = np.load(d / "truth.npz")
    m = doc["truth"]
    truth = RegionTruth(
        z["points"],
        z["normals"],
        z["pixels"],
        int(m["stride_px"]),
        z["depth_missing"],
        z["reachable"],
        z["q_reach"],
        float(m["margin_m"]),
        int(m["part_area_px"]),
    )
    return Case(
        doc["name"],
        scene,
        world,
        read_capture(d / "capture"),
        region,
        truth,
        checker(world, 0),
        doc["draw"],
        tuple(doc["rejected"]),
    )


__all__ = ["fingerprint", "load_case", "save_case"]
