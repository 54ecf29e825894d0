"""Job results as the page draws them: plans, robot TCP traces and twins with NDT layers."""

from __future__ import annotations

import io
import json
from dataclasses import dataclass, field
from functools import lru_cache
from typing import TYPE_CHECKING, Any

import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray

from . import _geometry as geo
from .errors import ViewerError

if TYPE_CHECKING:
    from backend.robot import ToolCalibration

    from ._client import ApiClient

F64 = NDArray[np.float64]
U8 = NDArray[np.uint8]

UNSCANNED_RGB = (255, 0, 255)
"""Un-scanned twin areas are magenta: a colour no NDT layer uses."""


@lru_cache(maxsize=1)
def _tool() -> ToolCalibration:
    from backend.robot import load_tool_calibration

    return load_tool_calibration("cw_probe")


def tcp_positions(q: ArrayLike) -> F64:
    """TCP positions (N, 3) in the base frame [m] of joint states (N, 6) or (6,) [rad]."""
    from backend.robot import fk

    T = fk(np.asarray(q, dtype=np.float64)) @ _tool().T_flange_tcp
    return np.asarray(T[:, :3, 3], dtype=np.float64)


@dataclass(frozen=True)
class PlanView:
    """What the page shows of a plan (base frame of the capture's station).

    Attributes:
        plan_id: The plan row.
        points: (M, 3) reachable waypoints in execution order [m].
        normals: (M, 3) outward unit normals at them.
        rejected: (R, 3) waypoints no collision-free configuration reaches [m].
        q_start: (6,) chosen start configuration [rad], if any.
        summary: Extra one-line text (counts, times) from the result.
    """

    plan_id: str
    points: F64
    normals: F64
    rejected: F64
    q_start: F64 | None
    summary: str = ""


def plan_from_document(plan_id: str, doc: dict[str, Any]) -> PlanView:
    """A :class:`PlanView` from a ``plan.json`` document (docs/plan-format.md).

    ``waypoints`` are the kept waypoints (``p``, ``n`` in the base frame), ``rejected`` the
    waypoints no collision-free configuration reaches, ``joint_path[0]`` the start.
    """
    wps = doc.get("waypoints") or []
    points = np.asarray([w["p"] for w in wps], dtype=np.float64).reshape(-1, 3)
    normals = np.asarray([w["n"] for w in wps], dtype=np.float64).reshape(-1, 3)
    rejected = np.asarray([r["p"] for r in doc.get("rejected") or []], dtype=np.float64).reshape(
        -1, 3
    )
    joint_path = doc.get("joint_path") or []
    q_start = np.asarray(joint_path[0], dtype=np.float64).reshape(6) if joint_path else None
    parts = []
    if doc.get("strategy"):
        parts.append(f"Start: {doc['strategy']}.")
    ap = doc.get("approach")
    if ap:
        parts.append(
            f"Approach {ap.get('duration_s', 0):.1f} s"
            + (" (RRT-Connect)." if ap.get("used_rrt") else " (joint line).")
        )
    return PlanView(plan_id, points, normals, rejected, q_start, " ".join(parts))


def fetch_plan(api: ApiClient, result: dict[str, Any]) -> PlanView:
    """The plan a ``plan`` job made, from its result (inline, or its JSON artifact)."""
    plan_id = str(result.get("plan_id") or result.get("id") or "")
    if isinstance(result.get("waypoints"), list):
        return plan_from_document(plan_id, result)
    digest = result.get("plan_digest") or result.get("document_digest")
    if not digest:
        raise ViewerError(
            f"the plan job's result has neither waypoints nor a plan artifact: keys {sorted(result)}"
        )
    return plan_from_document(plan_id, json.loads(api.artifact(str(digest))))


@dataclass(frozen=True)
class PickInfo:
    """What is under a click on the twin."""

    markdown: str
    ascan: tuple[F64, F64] | None


@dataclass
class TwinView:
    """A reconstructed twin: mesh plus per-vertex NDT layers.

    Attributes:
        mesh: Triangle mesh in the base frame [m].
        values: Layer name → (V,) per-vertex values; NaN where the layer has no data.
        units: Layer name → unit label.
        scanned: (V,) True for vertices covered by the scan.
        ascans: Optional (V, S) A-scan per vertex and its time axis (S,) [s].
    """

    mesh: trimesh.Trimesh
    values: dict[str, F64]
    units: dict[str, str] = field(default_factory=dict)
    scanned: NDArray[np.bool_] | None = None
    ascans: tuple[F64, F64] | None = None

    @property
    def layers(self) -> tuple[str, ...]:
        return tuple(self.values)

    def colours(self, layer: str, *, show_unscanned: bool) -> tuple[U8, tuple[float, float]]:
        """Vertex colours (V, 3) of ``layer`` and the (lo, hi) range of its colour bar."""
        n = len(self.mesh.vertices)
        if layer not in self.values:
            out = np.full((n, 3), 180, dtype=np.uint8)
            lo, hi = 0.0, 0.0
        else:
            v = self.values[layer]
            finite = v[np.isfinite(v)]
            lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
            out = geo.colormap(v, lo, hi)
        if show_unscanned and self.scanned is not None:
            out[~self.scanned] = UNSCANNED_RGB
        return out, (lo, hi)

    def mesh_with(self, colours: U8) -> trimesh.Trimesh:
        m = self.mesh.copy()
        m.visual = trimesh.visual.ColorVisuals(m, vertex_colors=colours)
        return m

    def pick(self, origin: F64, direction: F64) -> PickInfo | None:
        """Values at the first mesh hit of a ray (base frame), or None for a miss."""
        locs, _, tri = self.mesh.ray.intersects_location(
            origin[None], direction[None], multiple_hits=False
        )
        if len(locs) == 0:
            return None
        p = locs[0]
        face = self.mesh.faces[tri[0]]
        vi = int(face[np.argmin(np.linalg.norm(self.mesh.vertices[face] - p, axis=1))])
        lines = [f"**Point** ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m, vertex {vi}"]
        for name, v in self.values.items():
            lines.append(f"- {name}: {v[vi]:.4g} {self.units.get(name, '')}")
        if self.scanned is not None and not self.scanned[vi]:
            lines.append("- **not scanned**")
        ascan = None
        if self.ascans is not None:
            t, a = self.ascans
            ascan = (t * 1e6, a[vi])
        return PickInfo("\n".join(lines), ascan)


def twin_from_npz(mesh_bytes: bytes, layers_npz: bytes | None) -> TwinView:
    """A twin from a mesh file (PLY/GLB/STL bytes) and an ``.npz`` of per-vertex layers.

    The npz holds one (V,) array per layer, optionally ``scanned`` (V,) bool and
    ``ascan`` (V, S) with ``ascan_t`` (S,) [s]; ``units`` is a JSON string of labels.
    """
    loaded = trimesh.load(io.BytesIO(mesh_bytes), file_type=_sniff(mesh_bytes), force="mesh")
    if not isinstance(loaded, trimesh.Trimesh):
        raise ViewerError(f"the twin mesh is a {type(loaded).__name__}, not a triangle mesh")
    mesh = loaded
    values: dict[str, F64] = {}
    units: dict[str, str] = {}
    scanned = None
    ascans = None
    if layers_npz:
        with np.load(io.BytesIO(layers_npz), allow_pickle=False) as z:
            for k in z.files:
                if k == "scanned":
                    scanned = z[k].astype(bool)
                elif k == "units":
                    units = json.loads(str(z[k]))
                elif k not in ("ascan", "ascan_t"):
                    values[k] = z[k].astype(np.float64)
            if "ascan" in z.files and "ascan_t" in z.files:
                ascans = (z["ascan_t"].astype(np.float64), z["ascan"].astype(np.float64))
    return TwinView(mesh, values, units, scanned, ascans)


def _sniff(data: bytes) -> str:
    if data.startswith(b"ply"):
        return "ply"
    if data.startswith(b"glTF"):
        return "glb"
    return "stl"


def fetch_twin(api: ApiClient, result: dict[str, Any]) -> TwinView | None:
    """The twin a scan (or reconstruction) job produced, or None if its result has none."""
    mesh = result.get("twin_mesh_digest") or result.get("mesh_digest")
    if not mesh:
        return None
    layers = result.get("twin_layers_digest") or result.get("layers_digest")
    return twin_from_npz(api.artifact(str(mesh)), api.artifact(str(layers)) if layers else None)
