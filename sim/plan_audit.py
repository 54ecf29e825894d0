"""Ground truth of a planning case: the region's true surface, what the robot can reach of it.

:func:`region_truth` samples the operator's region on the true scene and decides, per
sample point, whether a UR10e configuration within its joint ranges puts the tcp on it
with tool z = −(true outward normal) at one of the yaws {0, π/2, π, 3π/2} about the normal
(relative to the capture camera's x axis projected into the tangent plane), clear of the
true scene by the planner's margin (the tool bodies ignoring the part within the contact
patch about the point) and of itself. Definitions in docs/planning-suite.md; the plan
itself is judged by :mod:`sim.plan_eval`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from backend.core.arrays import F64, Bool
from backend.core.transforms import invert_T, transform_points
from backend.perception import Roi
from backend.robot import UR10E, RobotDescription, ik_tcp, load_tool_calibration
from backend.robot import nearest_solution as _nearest

from .capture import Capture
from .world import World

YAWS = (0.0, 0.5 * np.pi, np.pi, 1.5 * np.pi)
"""Tool yaws about the normal tried for reachability [rad]."""


class ExactChecker(Protocol):
    """What the ground truth needs of an exact checker (``sim.truth.TruthChecker``)."""

    def env_collides(
        self,
        q: ArrayLike,
        *,
        margin_m: float = 0.0,
        patch_centers: ArrayLike | None = None,
        patch_radius_m: float = 0.035,
    ) -> Bool: ...

    def self_collides(self, q: ArrayLike, *, margin_m: float = 0.0) -> Bool: ...


def exact_collides(
    checker: ExactChecker, q: ArrayLike, *, margin_m: float, patch_centers: ArrayLike | None = None
) -> Bool:
    """(N,) True where configurations (N, 6) come within ``margin_m`` of the true scene or
    touch themselves (self-contact at zero margin).

    The self test is cheap and runs first; the scene is tested only for the rest.
    """
    Q = np.asarray(q, dtype=np.float64).reshape(-1, 6)
    hit = np.asarray(checker.self_collides(Q, margin_m=0.0), dtype=bool).copy()
    rest = ~hit
    if rest.any():
        P = None if patch_centers is None else np.asarray(patch_centers).reshape(-1, 3)[rest]
        hit[rest] = checker.env_collides(Q[rest], margin_m=margin_m, patch_centers=P)
    return hit


@dataclass(frozen=True)
class RegionTruth:
    """The region's true surface, sampled on the image grid, and its reachable part.

    Attributes:
        points: (M, 3) true surface points [m, base frame].
        normals: (M, 3) true outward unit normals there.
        pixels: (M, 2) their pixels (u, v).
        stride_px: Grid step of the samples [px].
        depth_missing: (M,) the capture has no depth at the pixel.
        reachable: (M,) the robot reaches the point (see the module docstring).
        q_reach: (M, 6) a configuration that reaches it [rad] (NaN where none).
        margin_m: Clearance asked of the arm and tool [m].
        part_area_px: Region pixels whose ray hits the part (counted on a 4 px grid, ×16).
    """

    points: F64
    normals: F64
    pixels: NDArray[np.int64]
    stride_px: int
    depth_missing: Bool
    reachable: Bool
    q_reach: F64
    margin_m: float
    part_area_px: int

    @property
    def n_points(self) -> int:
        return int(self.points.shape[0])

    @property
    def reachable_share(self) -> float:
        return float(self.reachable.mean()) if self.n_points else 0.0

    def summary(self) -> dict[str, Any]:
        return {
            "n_points": self.n_points,
            "stride_px": self.stride_px,
            "part_area_px": self.part_area_px,
            "n_reachable": int(self.reachable.sum()),
            "reachable_share": round(self.reachable_share, 4),
            "depth_missing_share": round(float(self.depth_missing.mean()), 4)
            if self.n_points
            else 0.0,
        }


def cast_region(
    world: World, station: int, capture: Capture, mask: Bool, stride_px: int
) -> tuple[F64, F64, NDArray[np.int64]]:
    """Cast the region's pixels on a ``stride_px`` grid onto the true scene.

    Grid pixels are ``(u, v) = (s//2 + i·s, s//2 + j·s)`` (pixel centres at integer
    coordinates, as the camera model). Hits on the part's front face are kept.

    Returns:
        ``(points (M, 3), normals (M, 3), pixels (M, 2))`` in the base frame; normals are
        the part's analytic outward normals.
    """
    s = int(stride_px)
    v, u = np.mgrid[s // 2 : mask.shape[0] : s, s // 2 : mask.shape[1] : s]
    sel = mask[v, u]
    u, v = u[sel], v[sel]
    K = capture.K
    d = np.column_stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones(u.size)])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    T_cell_cam = world.T_cell_base[station] @ capture.T_base_camera
    dc = np.ascontiguousarray(d @ T_cell_cam[:3, :3].T)
    o = np.ascontiguousarray(np.broadcast_to(T_cell_cam[:3, 3], dc.shape))
    hits = world.cast(o, dc)
    ok = (hits.geometry == 0) & np.isfinite(hits.t)
    p_cell = o[ok] + hits.t[ok, None] * dc[ok]
    T_part_cell = invert_T(world.T_cell_part)
    p_part = transform_points(T_part_cell, p_cell)
    n_part = world.part.normals(world.part.uv_of(p_part))
    n_cell = n_part @ world.T_cell_part[:3, :3].T
    front = np.einsum("ij,ij->i", n_cell, dc[ok]) < 0
    T_base_cell = world.T_base_cell(station)
    pts = transform_points(T_base_cell, p_cell[front])
    nrm = n_cell[front] @ T_base_cell[:3, :3].T
    pix = np.column_stack([u[ok][front], v[ok][front]]).astype(np.int64)
    return pts, nrm, pix


def region_truth(
    world: World,
    station: int,
    capture: Capture,
    roi: Roi,
    *,
    checker: ExactChecker,
    margin_m: float = 0.01,
    target_points: int = 1000,
    tool: str = "cw_probe",
    robot: RobotDescription = UR10E,
) -> RegionTruth:
    """The region's true surface sampled with about ``target_points`` points, and its reach.

    The grid stride is chosen from a first cast at 4 px so the part hits number about
    ``target_points`` (at least 2 px).

    Args:
        world: The built scene.
        station: Station index.
        capture: The capture the region was drawn on.
        roi: The region (even-odd rule).
        checker: Exact checker of the station's true scene.
        margin_m: Clearance to ask of the arm and tool [m].
        target_points: About how many samples to take.
        tool: Tool calibration name.
        robot: Arm description (joint ranges).
    """
    H, W = capture.depth_m.shape
    mask = roi.mask(W, H)
    n4 = cast_region(world, station, capture, mask, 4)[0].shape[0]
    stride = max(2, round(4.0 * float(np.sqrt(max(n4, 1) / float(target_points)))))
    pts, nrm, pix = cast_region(world, station, capture, mask, stride)
    missing = capture.depth_m[pix[:, 1], pix[:, 0]] <= 0
    ref = capture.T_base_camera[:3, 0]
    reach, q = reachable_points(
        pts,
        nrm,
        ref,
        checker,
        q_ref=capture.joint_positions,
        margin_m=margin_m,
        tool=tool,
        robot=robot,
    )
    return RegionTruth(pts, nrm, pix, stride, missing, reach, q, float(margin_m), 16 * n4)


def contact_poses(points: F64, normals: F64, ref: F64, yaws: tuple[float, ...] = YAWS) -> F64:
    """(M, Y, 4, 4) T_base_tcp on each point: z = −normal, x = ``ref`` projected into the
    tangent plane and turned by each yaw about z."""
    z = -np.asarray(normals, dtype=np.float64)
    r = np.broadcast_to(np.asarray(ref, dtype=np.float64), z.shape)
    x0 = r - np.einsum("ij,ij->i", r, z)[:, None] * z
    bad = np.linalg.norm(x0, axis=1) < 1e-6
    if bad.any():  # ref along the normal: any other tangent does
        alt = np.where(np.abs(z[bad, 0:1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        x0[bad] = alt - np.einsum("ij,ij->i", alt, z[bad])[:, None] * z[bad]
    x0 /= np.linalg.norm(x0, axis=1, keepdims=True)
    y0 = np.cross(z, x0)
    T = np.zeros((len(z), len(yaws), 4, 4))
    for j, a in enumerate(yaws):
        x = np.cos(a) * x0 + np.sin(a) * y0
        T[:, j, :3, 0] = x
        T[:, j, :3, 1] = np.cross(z, x)
        T[:, j, :3, 2] = z
        T[:, j, :3, 3] = points
        T[:, j, 3, 3] = 1.0
    return T


def reachable_points(
    points: F64,
    normals: F64,
    ref: F64,
    checker: ExactChecker,
    *,
    q_ref: F64 | None,
    margin_m: float,
    tool: str = "cw_probe",
    robot: RobotDescription = UR10E,
) -> tuple[Bool, F64]:
    """Which points (M, 3) a collision-free, in-range configuration reaches (see module).

    Every IK branch at every yaw is a candidate, in the ±2π wrap nearest ``q_ref`` that
    lies within the joint ranges (collisions do not depend on the wrap). Candidates are
    tried nearest to ``q_ref`` first, one round per rank, each round one batched exact
    check of the points not yet reached.

    Returns:
        ``(reachable (M,), q (M, 6))``: q is the first free candidate, NaN where none.
    """
    m = len(points)
    out = np.zeros(m, dtype=bool)
    q_out = np.full((m, 6), np.nan)
    if m == 0:
        return out, q_out
    cal = load_tool_calibration(tool)
    T = contact_poses(points, normals, ref).reshape(-1, 4, 4)
    ik = ik_tcp(T, cal, robot=robot)
    ref6 = np.zeros(6) if q_ref is None else np.asarray(q_ref, dtype=np.float64)
    # each candidate alone in its group: nearest_solution then only picks the wrap
    cand = _nearest(ik.q.reshape(-1, 1, 6), ref6, robot=robot).reshape(m, -1, 6)
    ok = np.all(np.isfinite(cand), axis=2)
    cost = np.where(ok, np.sum((cand - ref6) ** 2, axis=2), np.inf)
    order = np.argsort(cost, axis=1, kind="stable")
    for r in range(order.shape[1]):
        k = order[:, r]
        rows = np.nonzero(~out & ok[np.arange(m), k])[0]
        if rows.size == 0:
            continue
        q = cand[rows, k[rows]]
        hit = exact_collides(checker, q, margin_m=margin_m, patch_centers=points[rows])
        free = rows[~hit]
        out[free] = True
        q_out[free] = q[~hit]
    return out, q_out


__all__ = [
    "YAWS",
    "ExactChecker",
    "RegionTruth",
    "cast_region",
    "contact_poses",
    "exact_collides",
    "reachable_points",
    "region_truth",
]
