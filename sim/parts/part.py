"""The abstract part: a parametric outer surface with holes, defects, markers and paint.

Every part is a surface ``S(u, v)`` in its own ``part`` frame (metres) with an
(approximate) inverse ``uv_of(points)``. The base class turns that into a
hole-conforming triangle mesh (Delaunay in the parameter plane, hole rims
sampled on the surface), places markers, holes and defects in tangent frames,
and answers the queries the sensor models need: :meth:`Part.structure_at`,
:meth:`Part.albedo_at` and :meth:`Part.specular_at`.
"""

from __future__ import annotations

import abc
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import ClassVar, Literal

import numpy as np
import trimesh
from numpy.typing import NDArray
from scipy.spatial import Delaunay

from backend.core.arrays import F64
from backend.core.transforms import invert_T, transform_points

from ..errors import SimError
from ..markers import QRMarker, marker_albedo, planar_corners, qr_modules, tangent_frame
from ..structure import DefectKind, LocalStructure, Material


@dataclass(frozen=True)
class Patch:
    """A region of the surface given in a tangent frame.

    Attributes:
        T_part_patch: Frame (4, 4) in the part frame; z = outward normal at the centre.
        half_extents_m: Half sizes (2,) along the frame's x and y [m]; for a disk both are
            the radius.
        shape: ``"rect"`` or ``"disk"``.
    """

    T_part_patch: F64
    half_extents_m: F64
    shape: Literal["rect", "disk"] = "rect"

    def contains(self, points_part: F64, *, max_offset_m: float = 0.05) -> NDArray[np.bool_]:
        """(N,) True where points (N, 3) project into the patch (and lie near its plane)."""
        points_part = np.asarray(points_part, dtype=np.float64).reshape(-1, 3)
        hx, hy = self.half_extents_m
        # Axis-aligned pre-filter: only points within the patch's bounding ball are transformed.
        reach = float(np.hypot(hx, hy)) + max_offset_m
        c = self.T_part_patch[:3, 3]
        idx = np.flatnonzero(np.abs(points_part[:, 0] - c[0]) <= reach)
        for axis in (1, 2):
            idx = idx[np.abs(points_part[idx, axis] - c[axis]) <= reach]
        p = transform_points(invert_T(self.T_part_patch), points_part[idx])
        inside = np.abs(p[:, 2]) < max_offset_m
        if self.shape == "disk":
            inside &= (p[:, 0] / hx) ** 2 + (p[:, 1] / hy) ** 2 <= 1.0
        else:
            inside &= (np.abs(p[:, 0]) <= hx) & (np.abs(p[:, 1]) <= hy)
        out = np.zeros(len(points_part), dtype=bool)
        out[idx[inside]] = True
        return out


@dataclass(frozen=True)
class Defect:
    """An internal defect under a surface patch.

    Attributes:
        kind: Delamination, disbond or back-drilled region.
        patch: Its footprint on the outer surface.
        depth_m: Depth below the outer surface [m] (a back-drilled region leaves this much
            material, so the back wall moves up to it).
    """

    kind: DefectKind
    patch: Patch
    depth_m: float


@dataclass(frozen=True)
class HoleSpec:
    """A through hole requested at an approximate point of the part (part frame) [m]."""

    at: tuple[float, float, float]
    radius_m: float


@dataclass(frozen=True)
class MarkerSpec:
    """A QR marker requested at an approximate point; size includes the quiet zone [m]."""

    payload: str
    at: tuple[float, float, float]
    size_m: float
    rotation_rad: float = 0.0
    up: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class DefectSpec:
    """A defect requested at an approximate point: footprint (w, h) [m] and depth [m]."""

    kind: DefectKind
    at: tuple[float, float, float]
    size_m: tuple[float, float]
    depth_m: float
    shape: Literal["rect", "disk"] = "rect"
    rotation_rad: float = 0.0


@dataclass(frozen=True)
class PatchSpec:
    """A specular (glossy) region requested at an approximate point: size (w, h) [m]."""

    at: tuple[float, float, float]
    size_m: tuple[float, float]
    shape: Literal["rect", "disk"] = "rect"


@dataclass(frozen=True)
class Decorations:
    """Everything a scene adds to a bare part surface."""

    holes: Sequence[HoleSpec] = ()
    markers: Sequence[MarkerSpec] = ()
    defects: Sequence[DefectSpec] = ()
    specular: Sequence[PatchSpec] = ()
    paint_rgb: tuple[float, float, float] = (0.85, 0.85, 0.82)
    speckle: float = 0.06
    glossy: bool = False
    extra: dict[str, float] = field(default_factory=dict)


class Part(abc.ABC):
    """A part to inspect; subclasses define the surface ``S(u, v)``.

    Attributes:
        kind: Name used in scene files.
        material: Laminate material.
        holes: Through holes, as disks in tangent frames.
        defects: Internal defects.
        markers: QR markers on the surface.
        specular: Glossy regions (the D415 drops depth there).
    """

    kind: ClassVar[str]
    _normal_sign: ClassVar[float] = 1.0

    def __init__(self, material: Material, decorations: Decorations, mesh_step_m: float) -> None:
        self.material = material
        self.decorations = decorations
        self.mesh_step_m = float(mesh_step_m)
        self.holes = tuple(
            Patch(self.frame_at(h.at), np.array([h.radius_m, h.radius_m]), "disk")
            for h in decorations.holes
        )
        self.defects = tuple(
            Defect(
                d.kind,
                Patch(
                    self.frame_at(d.at, rotation_rad=d.rotation_rad),
                    0.5 * np.asarray(d.size_m, dtype=np.float64),
                    d.shape,
                ),
                d.depth_m,
            )
            for d in decorations.defects
        )
        self.specular = tuple(
            Patch(self.frame_at(s.at), 0.5 * np.asarray(s.size_m, dtype=np.float64), s.shape)
            for s in decorations.specular
        )
        self.markers = tuple(self._make_marker(m) for m in decorations.markers)

    # --- the surface (subclasses) -------------------------------------------------------
    @abc.abstractmethod
    def surface(self, uv: F64) -> F64:
        """Surface points (N, 3) [m] at parameters (N, 2)."""

    @abc.abstractmethod
    def uv_of(self, points_part: F64) -> F64:
        """Parameters (N, 2) of points (N, 3) on (or near) the surface."""

    @abc.abstractmethod
    def domain(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """Parameter box ``((u0, u1), (v0, v1))``."""

    def in_domain(self, uv: F64) -> NDArray[np.bool_]:
        """(N,) True where parameters lie on the part (default: the whole box)."""
        (u0, u1), (v0, v1) = self.domain()
        eps = 1e-9
        return (
            (uv[:, 0] >= u0 - eps)
            & (uv[:, 0] <= u1 + eps)
            & (uv[:, 1] >= v0 - eps)
            & (uv[:, 1] <= v1 + eps)
        )

    def domain_boundary(self, step: float) -> F64:
        """Parameter points (K, 2) on the domain boundary (default: the box edges)."""
        (u0, u1), (v0, v1) = self.domain()
        nu = max(2, int(np.ceil((u1 - u0) / step)) + 1)
        nv = max(2, int(np.ceil((v1 - v0) / step)) + 1)
        us, vs = np.linspace(u0, u1, nu), np.linspace(v0, v1, nv)
        return np.unique(
            np.concatenate(
                [
                    np.column_stack([us, np.full(nu, v0)]),
                    np.column_stack([us, np.full(nu, v1)]),
                    np.column_stack([np.full(nv, u0), vs]),
                    np.column_stack([np.full(nv, u1), vs]),
                ]
            ),
            axis=0,
        )

    def base_thickness(self, points_part: F64) -> F64:
        """Laminate thickness (N,) [m] without defects."""
        return np.full(len(points_part), self.thickness_m)

    def internal(self, points_part: F64) -> tuple[F64, F64]:
        """``(stiffener (N,) in [0, 1], core_thickness (N,) [m])``; default: none."""
        n = len(points_part)
        return np.zeros(n), np.zeros(n)

    @property
    def support_meshes(self) -> list[trimesh.Trimesh]:
        """Solid supports that belong to the part (part frame), e.g. bonded struts."""
        return []

    thickness_m: float = 0.005

    # --- geometry helpers ---------------------------------------------------------------
    def normals(self, uv: F64, h: float = 1e-6) -> F64:
        """Outward unit normals (N, 3) at parameters (N, 2) (central differences)."""
        du = self.surface(uv + np.array([h, 0.0])) - self.surface(uv - np.array([h, 0.0]))
        dv = self.surface(uv + np.array([0.0, h])) - self.surface(uv - np.array([0.0, h]))
        n = self._normal_sign * np.cross(du, dv)
        return np.asarray(n / np.linalg.norm(n, axis=1, keepdims=True))

    def frame_at(
        self,
        at: Sequence[float],
        *,
        rotation_rad: float = 0.0,
        up: Sequence[float] | None = None,
    ) -> F64:
        """Tangent frame (4, 4) at the surface point nearest ``at`` (part frame)."""
        uv = self.uv_of(np.asarray(at, dtype=np.float64)[None])
        if not self.in_domain(uv)[0]:
            raise SimError(f"point {list(at)} does not lie over the part's surface", field="at")
        p = self.surface(uv)[0]
        n = self.normals(uv)[0]
        return tangent_frame(
            p, n, up_hint=None if up is None else np.asarray(up, float), rotation_rad=rotation_rad
        )

    def lift(self, T_part_frame: F64, ab: F64, iterations: int = 8) -> F64:
        """Surface points (K, 3) whose orthogonal projection into a tangent frame is ``ab`` (K, 2)."""
        c, t1, t2 = T_part_frame[:3, 3], T_part_frame[:3, 0], T_part_frame[:3, 1]
        E = np.stack([t1, t2], axis=1)
        uv = self.uv_of(c + ab @ E.T)
        h = 1e-6
        for _ in range(iterations):
            s = self.surface(uv)
            cur = (s - c) @ E
            Ju = (self.surface(uv + np.array([h, 0.0])) - s) @ E / h
            Jv = (self.surface(uv + np.array([0.0, h])) - s) @ E / h
            J = np.stack([Ju, Jv], axis=2)
            uv = uv + np.linalg.solve(J, (ab - cur)[..., None])[..., 0]
        return self.surface(uv)

    def _make_marker(self, spec: MarkerSpec) -> QRMarker:
        T = self.frame_at(spec.at, rotation_rad=spec.rotation_rad, up=spec.up)
        modules = qr_modules(spec.payload)
        corners = self.lift(T, planar_corners(spec.size_m, modules.shape[0]))
        return QRMarker(spec.payload, T, float(spec.size_m), modules, corners)

    # --- mesh ---------------------------------------------------------------------------
    def _in_hole(self, points_part: F64) -> NDArray[np.bool_]:
        out = np.zeros(len(points_part), dtype=bool)
        for hole in self.holes:
            out |= hole.contains(points_part)
        return out

    def _build_param_mesh(self) -> tuple[trimesh.Trimesh, F64]:
        (u0, u1), (v0, v1) = self.domain()
        step = self.mesh_step_m
        us = np.linspace(u0, u1, max(2, int(np.ceil((u1 - u0) / step)) + 1))
        vs = np.linspace(v0, v1, max(2, int(np.ceil((v1 - v0) / step)) + 1))
        uv = np.stack(np.meshgrid(us, vs, indexing="ij"), axis=-1).reshape(-1, 2)
        keep = self.in_domain(uv)
        pts = self.surface(uv)
        for hole in self.holes:  # clear a margin so rim samples do not make slivers
            grown = Patch(hole.T_part_patch, hole.half_extents_m + 0.5 * step, "disk")
            keep &= ~grown.contains(pts)
        parts = [uv[keep], self.domain_boundary(step)]
        for hole in self.holes:
            r = float(hole.half_extents_m[0])
            k = max(24, int(np.ceil(2 * np.pi * r / (0.5 * step))))
            ang = np.linspace(0.0, 2 * np.pi, k, endpoint=False)
            ring = self.lift(hole.T_part_patch, r * np.column_stack([np.cos(ang), np.sin(ang)]))
            parts.append(self.uv_of(ring))
        uv_all = np.unique(np.concatenate(parts), axis=0)
        tri = Delaunay(uv_all).simplices
        centre_uv = uv_all[tri].mean(axis=1)
        ok = self.in_domain(centre_uv) & ~self._in_hole(self.surface(centre_uv))
        tri = tri[ok]
        verts = self.surface(uv_all)
        # Orient every face with the outward normal.
        fn = np.cross(verts[tri[:, 1]] - verts[tri[:, 0]], verts[tri[:, 2]] - verts[tri[:, 0]])
        flip = np.einsum("ij,ij->i", fn, self.normals(uv_all[tri].mean(axis=1))) < 0
        tri[flip] = tri[flip][:, ::-1]
        used = np.unique(tri)
        remap = -np.ones(len(uv_all), dtype=np.int64)
        remap[used] = np.arange(len(used))
        mesh = trimesh.Trimesh(verts[used], remap[tri], process=False)
        return mesh, uv_all[used]

    def _build_mesh(self) -> tuple[trimesh.Trimesh, F64]:
        return self._build_param_mesh()

    @cached_property
    def _mesh_and_uv(self) -> tuple[trimesh.Trimesh, F64]:
        return self._build_mesh()

    @property
    def mesh(self) -> trimesh.Trimesh:
        """The outer surface (part frame, metres) with holes cut, faces facing outward."""
        return self._mesh_and_uv[0]

    def chordal_error(self) -> float:
        """Largest distance [m] between mesh and true surface, sampled at each face's
        centroid and edge midpoints (an upper bound of the point-to-surface distance)."""
        mesh, uv = self._mesh_and_uv
        f = mesh.faces
        bary = np.array([[1, 1, 1], [1, 1, 0], [0, 1, 1], [1, 0, 1]], dtype=np.float64)
        bary /= bary.sum(axis=1, keepdims=True)
        worst = 0.0
        for b in bary:
            p_lin = np.einsum("k,fkd->fd", b, mesh.vertices[f])
            uv_b = np.einsum("k,fkd->fd", b, uv[f])
            worst = max(worst, float(np.max(np.linalg.norm(self.surface(uv_b) - p_lin, axis=1))))
        return worst

    # --- queries for the sensor models --------------------------------------------------
    def structure_at(self, points_part: F64) -> LocalStructure:
        """What lies under surface points (N, 3) (part frame): thickness, defects, stiffeners.

        Points inside a hole get thickness 0 (there is no material).
        """
        p = np.asarray(points_part, dtype=np.float64).reshape(-1, 3)
        n = len(p)
        thickness = self.base_thickness(p).astype(np.float64)
        stiffener, core = self.internal(p)
        depth = np.full(n, np.nan)
        kind = np.zeros(n, dtype=np.int8)
        for d in self.defects:
            inside = d.patch.contains(p)
            shallower = inside & ~(depth <= d.depth_m)
            depth[shallower] = d.depth_m
            kind[shallower] = int(d.kind)
            if d.kind == DefectKind.back_drilled:
                thickness[inside] = np.minimum(thickness[inside], d.depth_m)
                core[inside] = 0.0
                stiffener[inside] = 0.0
        hole = self._in_hole(p)
        thickness[hole] = 0.0
        core[hole] = 0.0
        stiffener[hole] = 0.0
        kind[hole] = int(DefectKind.none)
        depth[hole] = np.nan
        return LocalStructure(self.material, thickness, depth, kind, stiffener, core)

    def albedo_at(self, points_part: F64) -> F64:
        """Diffuse colour (N, 3) in [0, 1] at surface points (N, 3): paint, speckle, QR codes."""
        p = np.asarray(points_part, dtype=np.float64).reshape(-1, 3)
        paint = np.asarray(self.decorations.paint_rgb, dtype=np.float64)
        if self.decorations.speckle > 0:
            gain = 1.0 + self.decorations.speckle * value_noise(p, 0.012)
            rgb = gain[:, None] * paint
        else:
            rgb = np.broadcast_to(paint, (len(p), 3)).copy()
        for m in self.markers:
            on, grey = marker_albedo(m, p)
            rgb[on] = grey[on, None]
        return np.clip(rgb, 0.0, 1.0, out=rgb)

    def specular_at(self, points_part: F64) -> NDArray[np.bool_]:
        """(N,) True where the surface is glossy enough to blind the D415's stereo matcher."""
        p = np.asarray(points_part, dtype=np.float64).reshape(-1, 3)
        if self.decorations.glossy:
            return np.ones(len(p), dtype=bool)
        out = np.zeros(len(p), dtype=bool)
        for s in self.specular:
            out |= s.contains(p)
        return out


def value_noise(points: F64, cell_m: float, seed: int = 7) -> F64:
    """Smooth pseudo-random texture (N,) in about [-1, 1] at points (N, 3) [m].

    A sum of eight plane waves with seeded random directions, wavelengths spread
    around ``cell_m`` and phases: non-periodic over a part, cheap for a million
    points, and the same value for the same point whichever sensor asks.
    """
    g = np.random.default_rng(seed)
    k = g.normal(size=(6, 3))
    k /= np.linalg.norm(k, axis=1, keepdims=True)
    k *= (2 * np.pi / cell_m) * g.uniform(0.5, 2.0, size=(6, 1))
    phase = g.uniform(0, 2 * np.pi, size=6)
    # float32 keeps a megapixel frame cheap; phases stay exact to ~1e-7 m·k over a few metres.
    p = np.asarray(points, dtype=np.float32)
    k32, ph32 = k.astype(np.float32), phase.astype(np.float32)
    total = np.zeros(len(p), dtype=np.float32)
    for i in range(len(k)):  # elementwise, not BLAS (see sim.world.affine)
        arg = k32[i, 0] * p[:, 0] + k32[i, 1] * p[:, 1] + k32[i, 2] * p[:, 2] + ph32[i]
        total += np.sin(arg, out=arg)
    return np.asarray(np.clip(total.astype(np.float64) / np.sqrt(3.0), -1.0, 1.0))
