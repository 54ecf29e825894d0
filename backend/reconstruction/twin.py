"""Digital twin from the scan's laser points (SPEC §5.8, thesis ch. 4.4).

Laser hits (and the probe contact centres) with normals from the tool axis at the time
of each reading → voxel down-sampling → Open3D ball pivoting → one Laplacian smoothing
pass → a mesh. NDT layers become vertex attributes and colours: each vertex takes the
value of the scan's C-scan grid cell it projects into (the grid the PNGs and the export
use), plus ``indication`` (the id of the indication over it, 0 = none); vertices farther than half the probe face from the probe's contact path are
marked un-scanned (``scanned = 0``, drawn magenta). Exports PLY (with the attributes)
and GLB (colours) via trimesh.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import open3d as o3d
import trimesh
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree

from backend.core.arrays import F64
from backend.ndt import CScanGrid, colormap, colour_range

from .errors import ReconstructionError
from .heatmap import NO_DATA_RGB
from .surface_map import SurfaceFrame

UNSCANNED_RGB = (255, 0, 255)


@dataclass
class Twin:
    """A reconstructed mesh with per-vertex layers.

    Attributes:
        mesh: Triangle mesh in the base frame [m] (vertex colours show ``color_by``).
        layers: Per-vertex values (V,) by name (``scanned``, ``amplitude``, ``friction`` ...).
        color_by: Layer the colours show.
    """

    mesh: trimesh.Trimesh
    layers: dict[str, F64] = field(default_factory=dict)
    color_by: str = "scanned"

    def export(self, directory: str | Path, stem: str = "twin") -> tuple[Path, Path]:
        """Write ``<stem>.ply`` (with layers as vertex properties) and ``<stem>.glb``."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        m = self.mesh.copy()
        for k, v in self.layers.items():
            m.vertex_attributes[k] = np.asarray(v, dtype=np.float32)
        ply = d / f"{stem}.ply"
        ply.write_bytes(bytes(m.export(file_type="ply", include_attributes=True)))  # type: ignore[arg-type]
        glb = d / f"{stem}.glb"
        # Scene.export is unannotated: an error under --strict only, hence unused-ignore.
        scene = trimesh.Scene(self.mesh)
        glb.write_bytes(scene.export(file_type="glb"))  # type: ignore[no-untyped-call, unused-ignore]
        return ply, glb


def surface_points(
    laser_points_base: ArrayLike,
    T_base_tcp: ArrayLike,
    contact: ArrayLike,
    *,
    voxel_m: float = 0.002,
    include_tcp: bool = True,
) -> tuple[F64, F64]:
    """Surface samples and normals from recorded telemetry, while in contact.

    Args:
        laser_points_base: (N, L, 3) laser hits in the base frame; NaN without return.
        T_base_tcp: (N, 4, 4) tool poses.
        contact: (N,) contact flags.
        voxel_m: Down-sampling voxel [m].
        include_tcp: Add the probe contact centres (the tcp lies on the surface at the
            nominal force).

    Returns:
        points (P, 3) and unit outward normals (P, 3) (minus tool z at the reading).
    """
    lp = np.asarray(laser_points_base, dtype=np.float64)
    T = np.asarray(T_base_tcp, dtype=np.float64)
    c = np.asarray(contact, dtype=bool)
    n_tool = -T[:, :3, 2]
    pts = [lp[c].reshape(-1, 3)]
    nrm = [np.repeat(n_tool[c], lp.shape[1], axis=0)]
    if include_tcp:
        pts.append(T[c, :3, 3])
        nrm.append(n_tool[c])
    P = np.concatenate(pts)
    N = np.concatenate(nrm)
    ok = np.all(np.isfinite(P), axis=1)
    P, N = P[ok], N[ok]
    if len(P) == 0:
        return P, N
    key = np.floor(P / voxel_m).astype(np.int64)
    _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inv = inv.reshape(-1)
    cnt = np.bincount(inv).astype(np.float64)
    Pm = np.stack([np.bincount(inv, weights=P[:, i]) for i in range(3)], axis=1) / cnt[:, None]
    Nm = np.stack([np.bincount(inv, weights=N[:, i]) for i in range(3)], axis=1).astype(np.float64)
    Nm = Nm / np.linalg.norm(Nm, axis=1, keepdims=True)
    del first
    # A track lying on a voxel boundary splits into two near-duplicate rows; merge them.
    pairs = cKDTree(Pm).query_pairs(0.5 * voxel_m, output_type="ndarray")
    keep = np.ones(len(Pm), dtype=bool)
    keep[np.unique(pairs[:, 1])] = False
    return np.asarray(Pm[keep], dtype=np.float64), np.asarray(Nm[keep], dtype=np.float64)


def ball_pivot_mesh(
    points: ArrayLike, normals: ArrayLike, *, radii_m: tuple[float, ...] | None = None
) -> trimesh.Trimesh:
    """Ball pivoting (Open3D) + one Laplacian pass.

    Args:
        points: (P, 3) samples [m].
        normals: (P, 3) outward normals.
        radii_m: Ball radii; default 2, 4 and 8 times the 90th percentile of the
            nearest-neighbour spacing (voxel-averaged samples cluster, so the median
            spacing understates the sampling; neighbouring laser tracks lie farther apart
            than samples along a track).

    Raises:
        ReconstructionError: Fewer than 10 points or no triangle formed.
    """
    P = np.asarray(points, dtype=np.float64)
    if len(P) < 10:
        raise ReconstructionError(f"ball pivoting needs at least 10 points, got {len(P)}")
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(P))
    pcd.normals = o3d.utility.Vector3dVector(np.asarray(normals, dtype=np.float64))
    if radii_m is None:
        d, _ = cKDTree(P).query(P, k=2)
        s = float(np.percentile(d[:, 1], 90))
        radii_m = tuple(s * f for f in (2.0, 4.0, 8.0))
    mesh = o3d.geometry.TriangleMesh.create_from_point_cloud_ball_pivoting(
        pcd, o3d.utility.DoubleVector(list(radii_m))
    )
    if len(mesh.triangles) == 0:
        raise ReconstructionError("ball pivoting formed no triangle; the points are too sparse")
    mesh = mesh.filter_smooth_laplacian(number_of_iterations=1)
    mesh.remove_degenerate_triangles()
    mesh.remove_unreferenced_vertices()
    return trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.triangles), process=False)


def grid_values(grid: CScanGrid, frame: SurfaceFrame, points_base: ArrayLike) -> F64:
    """Values (N,) of the grid cells that base-frame points (N, 3) project into; NaN outside."""
    rows, cols = grid.cell_of(frame.to_2d(points_base))
    h, w = grid.image.shape
    ok = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
    out = np.full(len(rows), np.nan)
    out[ok] = grid.image[rows[ok], cols[ok]]
    return out


def grid_layers(
    grids: dict[str, CScanGrid],
    frame: SurfaceFrame,
    vertices: ArrayLike,
    indication_labels: ArrayLike | None = None,
) -> dict[str, F64]:
    """Vertex values (V,) of every map grid (one frame and cell grid), plus the layer
    ``indication`` from (H, W) indication ids on those cells when given."""
    out = {name: grid_values(g, frame, vertices) for name, g in grids.items()}
    if indication_labels is not None and grids:
        lab = np.asarray(indication_labels, dtype=np.float64)
        ref = next(iter(grids.values()))
        out["indication"] = grid_values(
            CScanGrid(lab, ref.origin_m, ref.cell_m, ref.count), frame, vertices
        )
    return out


def build_twin(
    points: ArrayLike,
    normals: ArrayLike,
    *,
    probe_path_base: ArrayLike,
    probe_half_width_m: float,
    layers: dict[str, tuple[F64, F64]] | None = None,
    grids: dict[str, CScanGrid] | None = None,
    frame: SurfaceFrame | None = None,
    indication_labels: ArrayLike | None = None,
    color_by: str = "scanned",
    layer_radius_m: float = 0.004,
) -> Twin:
    """Mesh the samples and attach NDT layers.

    Args:
        points: (P, 3) surface samples [m].
        normals: (P, 3) outward normals.
        probe_path_base: (K, 3) probe contact centres (where the probe actually was).
        probe_half_width_m: Half the probe face: vertices farther from the path are
            un-scanned.
        layers: name → (positions (M, 3) [m], values (M,)); each vertex takes the value
            of the nearest position within ``layer_radius_m`` (else NaN).
        grids: name → C-scan grid in ``frame``: each vertex takes its cell's value.
        frame: The grids' map frame (required with ``grids``).
        indication_labels: (H, W) indication ids on the grids' cells → layer ``indication``.
        color_by: Layer shown as vertex colours (viridis; un-scanned magenta).
        layer_radius_m: Search radius of the ``layers`` lookup [m].
    """
    mesh = ball_pivot_mesh(points, normals)
    V = np.asarray(mesh.vertices)
    path = np.asarray(probe_path_base, dtype=np.float64).reshape(-1, 3)
    d, _ = cKDTree(path).query(V) if len(path) else (np.full(len(V), np.inf), None)
    out: dict[str, F64] = {"scanned": (d <= probe_half_width_m).astype(np.float64)}
    for name, (pos, val) in (layers or {}).items():
        pos = np.asarray(pos, dtype=np.float64).reshape(-1, 3)
        val = np.asarray(val, dtype=np.float64).reshape(-1)
        ok = np.isfinite(val) & np.all(np.isfinite(pos), axis=1)
        if not np.any(ok):
            out[name] = np.full(len(V), np.nan)
            continue
        dd, ii = cKDTree(pos[ok]).query(V)
        out[name] = np.where(dd <= layer_radius_m, val[ok][ii], np.nan)
    if grids:
        if frame is None:
            raise ReconstructionError("grid layers need the map frame they live in")
        out.update(grid_layers(grids, frame, V, indication_labels))
    colour_twin(mesh, out, color_by)
    return Twin(mesh, out, color_by)


def colour_twin(mesh: trimesh.Trimesh, layers: dict[str, F64], color_by: str) -> None:
    """Set vertex colours from a layer (viridis on its fixed scale; NaN grey; un-scanned magenta)."""
    scanned = layers["scanned"] > 0.5
    if color_by == "scanned" or color_by not in layers:
        rgb = np.where(scanned[:, None], np.array([[60, 170, 90]]), np.array([UNSCANNED_RGB]))
    else:
        v = layers[color_by]
        lo, hi = colour_range(color_by, v)
        rgb = colormap(v, lo, hi, nan_rgb=NO_DATA_RGB).astype(np.int64)
        rgb[~scanned] = UNSCANNED_RGB
    rgba = np.concatenate([rgb, np.full((len(rgb), 1), 255)], axis=1).astype(np.uint8)
    mesh.visual.vertex_colors = rgba  # type: ignore[union-attr]


def distance_to_mesh(twin_vertices: ArrayLike, truth: trimesh.Trimesh) -> F64:
    """Unsigned distance (V,) [m] of vertices to a reference mesh (simulation ground truth)."""
    _, d, _ = trimesh.proximity.closest_point(  # type: ignore[no-untyped-call, unused-ignore]
        truth, np.asarray(twin_vertices, dtype=np.float64)
    )
    return np.asarray(d, dtype=np.float64)
