"""One twin of a whole hull from its stations' scan twins (SPEC §5.8 and §5.10, thesis ch. 7).

Each station's twin lies in its own base frame; ``stitch.json`` gives every base's pose in
the reference frame. :func:`merge_twins` moves them there and resolves the overlaps: where
two stations' surfaces lie within ``overlap_m`` of each other, the station that scanned
the place (``scanned`` layer) owns it, and among those that did, the one whose base is
nearer (a shorter reach, the smaller error of its kinematics and of its link). The kept
vertices of all stations are meshed again as one surface (ball pivoting, as a station's
twin), so the seams close; every new vertex takes its layers from the nearest kept source
vertex, and a ``station`` layer says whose data it carries. Un-scanned places (gaps between
stations, missed areas) stay ``scanned = 0``, drawn magenta.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from backend.core.arrays import F64
from backend.core.transforms import transform_points

from .errors import ReconstructionError
from .twin import Twin, ball_pivot_mesh, colour_twin

OVERLAP_M = 0.005
"""Surfaces of two stations within this distance [m] are one place of the hull."""


@dataclass(frozen=True)
class StationTwin:
    """A station's scan twin and where its base is.

    Attributes:
        station: Station name (as in ``stitch.json``).
        twin: The twin in the station's base frame.
        T_ref_base: (4, 4) the base's pose in the reference frame.
    """

    station: str
    twin: Twin
    T_ref_base: F64


@dataclass(frozen=True)
class HullTwin:
    """The merged twin and its coverage.

    Attributes:
        twin: The mesh in the reference frame with every station's layers and ``station``
            (index into ``stations`` of whose data a vertex carries).
        stations: Station names in the order of the ``station`` layer.
        area_m2: Surface areas: ``total``, ``scanned``, ``unscanned`` (gaps and misses), and
            per station what it contributes (``station:<name>``) [m²].
        overlap_m2: Scanned area two or more stations covered, before merging [m²].
    """

    twin: Twin
    stations: list[str]
    area_m2: dict[str, float]
    overlap_m2: float


def load_twin(path: str | Path) -> Twin:
    """A twin written by :meth:`Twin.export` (``twin.ply`` with its vertex layers)."""
    mesh = trimesh.load_mesh(Path(path), file_type="ply", process=False)
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ReconstructionError(f"{path} holds no triangle mesh")
    layers: dict[str, F64] = {}
    found = dict(mesh.vertex_attributes)
    raw = mesh.metadata.get("_ply_raw", {}).get("vertex", {}).get("data")  # trimesh's PLY reader
    if raw is not None and raw.dtype.names:
        found |= {k: raw[k] for k in raw.dtype.names if k not in ("x", "y", "z")}
    for name, values in found.items():
        a = np.asarray(values).reshape(-1)
        if a.ndim == 1 and len(a) == len(mesh.vertices) and np.issubdtype(a.dtype, np.floating):
            layers[name] = a.astype(np.float64)
    if "scanned" not in layers:
        raise ReconstructionError(f"{path} has no 'scanned' vertex layer (not a scan twin)")
    clean = trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), process=False)
    return Twin(clean, layers, "scanned")


def _outward_normals(mesh: trimesh.Trimesh, eye: F64) -> F64:
    """Vertex normals (V, 3) turned toward ``eye`` (the robot's side of the surface)."""
    n = np.array(mesh.vertex_normals, dtype=np.float64)
    flip = np.einsum("ij,ij->i", n, eye - np.asarray(mesh.vertices)) < 0
    n[flip] *= -1
    return n


def _face_area(mesh: trimesh.Trimesh, vertex_mask: np.ndarray) -> float:
    faces = np.asarray(mesh.faces)
    keep = np.all(vertex_mask[faces], axis=1)
    return float(np.asarray(mesh.area_faces)[keep].sum())


def merge_twins(
    stations: Sequence[StationTwin],
    *,
    overlap_m: float = OVERLAP_M,
    color_by: str = "amplitude",
) -> HullTwin:
    """The hull twin of ``stations`` in the reference frame (see the module docstring).

    Raises:
        ReconstructionError: No station, or two stations of one name.
    """
    if not stations:
        raise ReconstructionError("no station twins to merge")
    names = [s.station for s in stations]
    if len(set(names)) != len(names):
        raise ReconstructionError(f"a station appears twice: {names}")
    verts, normals, scanned, base_dist = [], [], [], []
    for s in stations:
        T = np.asarray(s.T_ref_base, dtype=np.float64)
        m = s.twin.mesh
        v = transform_points(T, np.asarray(m.vertices, dtype=np.float64))
        n = _outward_normals(m, np.array([0.0, 0.0, 0.5])) @ T[:3, :3].T  # toward the robot
        verts.append(v)
        normals.append(n)
        scanned.append(np.asarray(s.twin.layers["scanned"]) > 0.5)
        base_dist.append(np.linalg.norm(v - T[:3, 3], axis=1))
    owner_all = np.concatenate([np.full(len(v), i) for i, v in enumerate(verts)])
    V, N = np.concatenate(verts), np.concatenate(normals)
    S, D = np.concatenate(scanned), np.concatenate(base_dist)
    # Rank of a vertex as the owner of its place: scanned first, then the nearer base.
    rank = np.where(S, 0.0, 1e3) + D
    keep = np.ones(len(V), dtype=bool)
    overlap = np.zeros(len(V), dtype=bool)
    trees = [cKDTree(v) for v in verts]
    start = np.cumsum([0] + [len(v) for v in verts])
    for i in range(len(stations)):
        own = slice(start[i], start[i + 1])
        for j in range(len(stations)):
            if i == j:
                continue
            d, k = trees[j].query(V[own], distance_upper_bound=overlap_m)
            near = np.isfinite(d)
            other = start[j] + np.where(near, k, 0)
            beaten = near & (rank[other] < rank[own])
            keep[own] &= ~beaten
            overlap[own] |= near & S[own] & S[other]
    if not np.any(keep):
        raise ReconstructionError("no vertex left after resolving the overlaps")
    overlap_m2 = 0.5 * sum(
        _face_area(
            trimesh.Trimesh(verts[i], stations[i].twin.mesh.faces, process=False),
            overlap[start[i] : start[i + 1]],
        )
        for i in range(len(stations))
    )
    mesh = ball_pivot_mesh(V[keep], N[keep])
    src = np.flatnonzero(keep)
    _, nearest = cKDTree(V[src]).query(np.asarray(mesh.vertices))
    origin = src[nearest]
    layers: dict[str, F64] = {}
    layer_names = sorted({k for s in stations for k in s.twin.layers})
    for name in layer_names:
        values = np.concatenate(
            [
                np.asarray(s.twin.layers.get(name, np.full(len(s.twin.mesh.vertices), np.nan)))
                for s in stations
            ]
        )
        layers[name] = values[origin].astype(np.float64)
    layers["scanned"] = np.nan_to_num(layers["scanned"], nan=0.0)
    layers["station"] = owner_all[origin].astype(np.float64)
    colour_twin(mesh, layers, color_by)
    sc = layers["scanned"] > 0.5
    area = {
        "total": float(mesh.area),
        "scanned": _face_area(mesh, sc),
        "unscanned": float(mesh.area) - _face_area(mesh, sc),
    }
    for i, name in enumerate(names):
        area[f"station:{name}"] = _face_area(mesh, sc & (layers["station"] == i))
    return HullTwin(Twin(mesh, layers, color_by), names, area, overlap_m2)


__all__ = ["OVERLAP_M", "HullTwin", "StationTwin", "load_twin", "merge_twins"]
