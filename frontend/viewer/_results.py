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
from pydantic import ValidationError

from backend.formats import PlanDocument, first_error
from backend.ndt import colormap, colour_range

from .errors import ViewerError

if TYPE_CHECKING:
    from backend.robot import ToolCalibration

    from ._client import ApiClient

from backend.core.arrays import F64, U8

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
    """A :class:`PlanView` from a ``plan.json`` document (docs/plan-format.md), validated
    by its document model.

    ``waypoints`` are the kept waypoints (``p``, ``n`` in the base frame), ``rejected`` the
    waypoints no collision-free configuration reaches, ``joint_path[0]`` the start.

    Raises:
        ViewerError: The document is not a valid version-2 plan (names the first key).
    """
    try:
        plan = PlanDocument.model_validate(doc)
    except ValidationError as exc:
        where, msg = first_error(exc)
        raise ViewerError(f"the plan is not a valid plan.json: {where or 'plan'}: {msg}") from None
    points = np.asarray([w.p for w in plan.waypoints], dtype=np.float64).reshape(-1, 3)
    normals = np.asarray([w.n for w in plan.waypoints], dtype=np.float64).reshape(-1, 3)
    rejected = np.asarray([r.p for r in plan.rejected], dtype=np.float64).reshape(-1, 3)
    q_start = np.asarray(plan.joint_path[0], dtype=np.float64).reshape(6)
    parts = [f"Start: {plan.strategy}."]
    meta = plan.meta
    if plan.approach is not None:
        parts.append(
            f"Approach {plan.approach.duration_s:.1f} s"
            + (" (RRT-Connect)." if plan.approach.used_rrt else " (joint line).")
        )
    elif meta.get("approach_error"):
        parts.append(f"No approach ({meta['approach_error']}): the scan will refuse this plan.")
    if meta.get("planned_fraction") is not None:
        parts.append(f"Planned {100 * float(meta['planned_fraction']):.1f} % of the region.")
    if meta.get("n_transfers"):
        parts.append(f"{meta['n_transfers']} transfer(s).")
    est = meta.get("estimated_duration_s")
    if isinstance(est, dict) and "total_s" in est:
        parts.append(f"Estimated scan {float(est['total_s']) / 60:.1f} min.")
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
    """A reconstructed twin (docs/scan-format.md ``twin.ply``) with its NDT layers.

    Attributes:
        mesh: Triangle mesh in the base frame [m].
        values: Layer name → (V,) per-vertex values; NaN where the layer has no data.
        units: Layer name → unit label.
        scanned: (V,) True for vertices within half the probe face of the contact path.
        ascans: A-scans ``(p_base (M, 3) probe positions, t (S,) [s], samples (M, S))``.
    """

    mesh: trimesh.Trimesh
    values: dict[str, F64]
    units: dict[str, str] = field(default_factory=dict)
    scanned: NDArray[np.bool_] | None = None
    ascans: tuple[F64, F64, F64] | None = None
    _picking: tuple[trimesh.Trimesh, Any] | None = field(
        default=None, init=False, repr=False, compare=False
    )

    @property
    def layers(self) -> tuple[str, ...]:
        return tuple(self.values)

    def colours(self, layer: str, *, show_unscanned: bool) -> tuple[U8, tuple[float, float]]:
        """Vertex colours (V, 3) of ``layer`` and the (lo, hi) range of its colour bar.

        The range is the layer's fixed scale (``backend.ndt.SCALES``, as in the C-scan PNGs);
        a layer without one uses the 1st–99th percentile of its finite values.
        """
        n = len(self.mesh.vertices)
        if layer not in self.values:
            out = np.full((n, 3), 180, dtype=np.uint8)
            lo, hi = 0.0, 0.0
        else:
            v = self.values[layer]
            lo, hi = colour_range(layer, v)  # the fixed scale the PNGs and the twin use
            out = colormap(v, lo, hi)
        if show_unscanned and self.scanned is not None:
            out[~self.scanned] = UNSCANNED_RGB
        return out, (lo, hi)

    def mesh_with(self, colours: U8) -> trimesh.Trimesh:
        m = self.mesh.copy()
        m.visual = trimesh.visual.ColorVisuals(m, vertex_colors=colours)
        return m

    def _raycaster(self) -> Any:
        """The Open3D ``RaycastingScene`` of :attr:`mesh` (built once per mesh object)."""
        cached = self._picking
        if cached is not None and cached[0] is self.mesh:
            return cached[1]
        import open3d as o3d

        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(
            o3d.core.Tensor.from_numpy(np.ascontiguousarray(self.mesh.vertices, dtype=np.float32)),
            o3d.core.Tensor.from_numpy(np.ascontiguousarray(self.mesh.faces, dtype=np.uint32)),
        )
        self._picking = (self.mesh, scene)
        return scene

    def _first_hit(self, origin: F64, direction: F64) -> tuple[F64, int] | None:
        """First mesh hit ``(point (3,), triangle index)`` of a ray (base frame), or None."""
        import open3d as o3d

        ray = np.concatenate([origin, direction]).astype(np.float32)[None]
        hit = self._raycaster().cast_rays(o3d.core.Tensor.from_numpy(ray))
        t = float(hit["t_hit"].numpy()[0])
        if not np.isfinite(t):
            return None
        return origin + t * direction, int(hit["primitive_ids"].numpy()[0])

    def prepare_picking(self) -> None:
        """Build the ray-casting structure now (a 200k-triangle twin: ~0.3 s), not on the
        operator's first click."""
        c = np.asarray(self.mesh.centroid, dtype=np.float64)
        self._first_hit(c + np.array([0.0, 0.0, 1e3]), np.array([0.0, 0.0, -1.0]))

    def pick(self, origin: F64, direction: F64) -> PickInfo | None:
        """Values at the first mesh hit of a ray (base frame), or None for a miss."""
        hit = self._first_hit(
            np.asarray(origin, dtype=np.float64).reshape(3),
            np.asarray(direction, dtype=np.float64).reshape(3),
        )
        if hit is None:
            return None
        p, tri = hit
        face = self.mesh.faces[tri]
        vi = int(face[np.argmin(np.linalg.norm(self.mesh.vertices[face] - p, axis=1))])
        lines = [f"**Point** ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m, vertex {vi}"]
        for name, v in self.values.items():
            lines.append(f"- {name}: {v[vi]:.4g} {self.units.get(name, '')}")
        if self.scanned is not None and not self.scanned[vi]:
            lines.append("- **not scanned**")
        ascan = None
        if self.ascans is not None and len(self.ascans[0]):
            pos, t, samples = self.ascans
            j = int(np.argmin(np.linalg.norm(pos - p, axis=1)))
            lines.append(f"- A-scan {j}, fired {1e3 * np.linalg.norm(pos[j] - p):.1f} mm away")
            ascan = (t * 1e6, samples[j])
        return PickInfo("\n".join(lines), ascan)


LAYER_UNITS = {"amplitude": "", "backwall": "", "tof": "s", "offset": "m", "friction": "μ"}


def twin_from_ply(ply_bytes: bytes, ascans_npz: bytes | None = None) -> TwinView:
    """A twin from ``twin.ply`` (layers as vertex properties) and optionally ``ascans.npz``."""
    mesh = trimesh.load(io.BytesIO(ply_bytes), file_type="ply", process=False, force="mesh")
    if not isinstance(mesh, trimesh.Trimesh):
        raise ViewerError(f"twin.ply holds a {type(mesh).__name__}, not a triangle mesh")
    attrs: dict[str, Any] = dict(getattr(mesh, "vertex_attributes", {}) or {})
    raw = mesh.metadata.get("_ply_raw", {}).get("vertex", {}).get("data")
    if raw is not None and getattr(raw, "dtype", None) is not None and raw.dtype.names:
        for name in raw.dtype.names:
            attrs.setdefault(name, raw[name])
    n = len(mesh.vertices)
    skip = {"x", "y", "z", "red", "green", "blue", "alpha", "nx", "ny", "nz", "color"}
    values: dict[str, F64] = {}
    scanned = None
    for k, v in attrs.items():
        a = np.asarray(v)
        if k in skip or a.shape[:1] != (n,) or a.ndim != 1:
            continue
        if k == "scanned":
            scanned = a.astype(np.float64) > 0.5
        else:
            values[k] = a.astype(np.float64)
    ascans = None
    if ascans_npz:
        with np.load(io.BytesIO(ascans_npz), allow_pickle=False) as z:
            samples = z["samples"].astype(np.float64)
            pos = z["T_base_tcp"][:, :3, 3].astype(np.float64)
            t = np.arange(samples.shape[1]) / float(z["sample_rate_hz"])
        ascans = (pos, t, samples)
    units = {k: LAYER_UNITS.get(k, "") for k in values}
    return TwinView(mesh, values, units, scanned, ascans)


def fetch_twin(api: ApiClient, result: dict[str, Any]) -> TwinView | None:
    """The twin of a ``scan`` job's result (``artifacts["twin.ply"]``), None if it made none."""
    files = result.get("artifacts") or {}
    ply = files.get("twin.ply")
    if not ply:
        return None
    asc = files.get("ascans.npz")
    return twin_from_ply(api.artifact(str(ply)), api.artifact(str(asc)) if asc else None)
