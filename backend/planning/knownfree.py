"""Space known to be free though the camera did not see it.

- The volume the arm itself occupied on its way to the capture configuration
  (``Capture.joint_path_to_capture``): the arm's capsules at states along the joint
  polyline sampled at ≤ ``step_rad`` per joint, rasterised into a voxel grid. Only the
  voxels whose whole cube lies inside one capsule count (a subset of the swept volume,
  so the claim "free" is never too generous); the tool's boxes are left out.
- Declared free zones (boxes, cylinders) of the station's cell description.

The robot's own bodies at the states it passed through are known free too: the
checker's cover spheres of the arm and the tool (``build_sphere_model``) at every
sampled state, grown by ``SPHERE_TOL_M`` (so the checker's spheres at the capture
configuration fit; the claim exceeds the bodies by the covers' overshoot and 5 mm).

A ball is known free if it lies inside one declared zone, about one axis sample as
above, or inside the rasterised swept volume: with ``e(c)`` the distance from the voxel centre c nearest x to the nearest voxel
centre not in it (``scipy.ndimage.distance_transform_edt``), the ball B(x, ρ) is inside
when ``e(c) − |x − c| − h ≥ ρ``, h the voxel's half-diagonal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.ndimage import distance_transform_edt
from scipy.spatial import cKDTree

from backend.core.arrays import F64, Bool
from backend.robot import UR10E, RobotDescription, ToolCalibration

from .geometry import build_sphere_model, frames_fast, primitives

CANDIDATES = 1_500_000
"""Most candidate voxels tested at once while rasterising (bounds the memory)."""


def sample_path(path: ArrayLike, step_rad: float) -> F64:
    """States (K, 6) along a joint polyline (M, 6), no joint moving more than ``step_rad``
    between neighbours (the vertices included)."""
    Q = np.asarray(path, dtype=np.float64).reshape(-1, 6)
    if Q.shape[0] < 2:
        return Q.copy()
    n = np.maximum(np.ceil(np.abs(np.diff(Q, axis=0)).max(axis=1) / step_rad), 1).astype(int)
    seg = np.repeat(np.arange(n.size), n)
    t = np.concatenate([np.arange(k) / k for k in n])
    return np.vstack([Q[seg] + t[:, None] * (Q[seg + 1] - Q[seg]), Q[-1:]])


@dataclass(frozen=True)
class KnownFree:
    """Known-free space: a rasterised swept volume and declared boxes and cylinders.

    Attributes:
        origin: (3,) centre of voxel (0, 0, 0) [m] (base frame).
        voxel_m: Voxel edge [m].
        depth: (nx, ny, nz) distance from each voxel centre to the nearest voxel centre
            outside the swept volume [m] (0 outside); empty when there is no path.
        box_inv: (B, 3, 4) base-to-box transforms of the declared free boxes.
        box_half: (B, 3) their half sides [m].
        cyl_inv: (C, 3, 4) base-to-cylinder transforms of the declared free cylinders.
        cyl_size: (C, 2) their radius and half height [m].
    """

    origin: F64
    voxel_m: float
    depth: NDArray[np.float32]
    box_inv: F64
    box_half: F64
    cyl_inv: F64
    cyl_size: F64
    axis_trees: tuple[cKDTree, F64] | tuple[()] = ()

    @classmethod
    def build(
        cls,
        *,
        path: ArrayLike | None,
        tool: ToolCalibration,
        robot: RobotDescription = UR10E,
        boxes: tuple[F64, F64] | None = None,
        cylinders: tuple[F64, F64] | None = None,
        voxel_m: float = 0.02,
        step_rad: float = 0.02,
    ) -> KnownFree:
        """Rasterise the arm along ``path`` (M, 6) [rad] and keep the declared zones.

        Args:
            path: Joint polyline the robot moved along to the capture (or None).
            tool: Tool calibration (its boxes are not rasterised).
            robot: Arm description.
            boxes: Declared free boxes: poses (B, 4, 4) and half sides (B, 3).
            cylinders: Declared free cylinders: poses (C, 4, 4) and (radius, half height) (C, 2).
            voxel_m: Voxel edge of the swept volume's grid [m].
            step_rad: Largest joint step between rasterised states [rad].
        """
        h = 0.5 * np.sqrt(3.0) * voxel_m
        origin = np.zeros(3)
        depth = np.zeros((0, 0, 0), dtype=np.float32)
        if path is not None and np.asarray(path).size:
            S = sample_path(path, step_rad)
            F = frames_fast(S, robot)  # (8, K, 3, 4)
            pts, rad = [], []
            for p in primitives(tool, robot):
                if p.kind != "capsule" or p.radius <= h:
                    continue
                # points along the segment, every voxel; balls of radius r − h about them
                n = max(int(np.ceil(2 * p.half_length / voxel_m)), 1) + 1
                local = np.zeros((n, 4))
                local[:, 2] = np.linspace(-p.half_length, p.half_length, n)
                local[:, 3] = 1.0
                local = local @ p.T_frame_prim.T
                T = F[p.frame]  # (K, 3, 4)
                pts.append((T @ local.T).transpose(0, 2, 1).reshape(-1, 3))
                rad.append(np.full(T.shape[0] * n, p.radius - h))
            if pts:
                P, r = np.concatenate(pts), np.concatenate(rad)
                origin = np.floor((P.min(axis=0) - r.max()) / voxel_m) * voxel_m - voxel_m
                top = P.max(axis=0) + r.max() + voxel_m
                shape = tuple(np.ceil((top - origin) / voxel_m).astype(int) + 1)
                inside = np.zeros(shape, dtype=bool)
                kmax = int(np.ceil(r.max() / voxel_m))
                g = np.arange(-kmax, kmax + 1)
                off = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
                base = np.rint((P - origin) / voxel_m).astype(np.int64)
                # points per batch: their candidate voxels stay ~1.5 M (memory bound)
                batch = max(1, CANDIDATES // len(off))
                for rr in np.unique(r):
                    sel = np.nonzero(r == rr)[0]
                    for a in range(0, sel.size, batch):
                        s = sel[a : a + batch]
                        # voxel centres within rr of the point (the point itself is off-grid)
                        cand = (base[s][:, None, :] + off[None]).reshape(-1, 3)
                        d = origin + cand * voxel_m - np.repeat(P[s], len(off), axis=0)
                        keep = cand[np.einsum("ij,ij->i", d, d) <= rr * rr]
                        inside[keep[:, 0], keep[:, 1], keep[:, 2]] = True
                depth = distance_transform_edt(inside, sampling=voxel_m).astype(np.float32)
        trees: tuple[cKDTree, F64] | tuple[()] = ()
        if path is not None and np.asarray(path).size:
            trees = _axis_trees(sample_path(path, step_rad), tool, robot)
        bT, bh = boxes if boxes is not None else (np.zeros((0, 4, 4)), np.zeros((0, 3)))
        cT, cs = cylinders if cylinders is not None else (np.zeros((0, 4, 4)), np.zeros((0, 2)))
        return cls(
            origin,
            float(voxel_m),
            depth,
            inverse_poses(bT),
            bh,
            inverse_poses(cT),
            cs,
            trees,
        )

    @property
    def empty(self) -> bool:
        """True when nothing is known free."""
        return (
            self.depth.size == 0
            and len(self.axis_trees) == 0
            and not len(self.box_half)
            and not len(self.cyl_size)
        )

    def contains(self, x: ArrayLike, radius: ArrayLike) -> Bool:
        """(...,) True where the ball (centre x (..., 3) [m], radius (...,) [m]) lies in
        known-free space (conservative: False may still be free)."""
        X = np.asarray(x, dtype=np.float64)
        shape = X.shape[:-1]
        P = X.reshape(-1, 3)
        rho = np.broadcast_to(np.asarray(radius, dtype=np.float64), shape).reshape(-1)
        out = np.zeros(P.shape[0], dtype=bool)
        if self.depth.size:
            f = (P - self.origin) / self.voxel_m
            ijk = np.rint(f).astype(np.int64)
            ok = np.all((ijk >= 0) & (ijk < np.array(self.depth.shape)), axis=1)
            i = np.nonzero(ok)[0]
            e = self.depth[ijk[i, 0], ijk[i, 1], ijk[i, 2]]
            off = np.linalg.norm(f[i] - ijk[i], axis=1) * self.voxel_m
            h = 0.5 * np.sqrt(3.0) * self.voxel_m
            out[i] = e - off - h >= rho[i]
        if self.axis_trees:
            tree, allowed = self.axis_trees
            top = float(allowed.max())
            rest = np.nonzero(~out & (rho < top))[0]
            if rest.size:
                # the nearest few centres: one of them holds the ball if any near one does
                d, j = tree.query(P[rest], k=NEAREST, distance_upper_bound=top)
                a = np.append(allowed, -np.inf)[j]  # missing neighbours hold nothing
                out[rest] = np.any(d + rho[rest, None] <= a, axis=1)
        for Ti, hb in zip(self.box_inv, self.box_half, strict=True):
            loc = P @ Ti[:, :3].T + Ti[:, 3]
            out |= np.all(np.abs(loc) + rho[:, None] <= hb, axis=1)
        for Ti, (r, hz) in zip(self.cyl_inv, self.cyl_size, strict=True):
            loc = P @ Ti[:, :3].T + Ti[:, 3]
            out |= (np.hypot(loc[:, 0], loc[:, 1]) + rho <= r) & (np.abs(loc[:, 2]) + rho <= hz)
        return out.reshape(shape)


NEAREST = 8
"""Sphere centres looked at per ball (the nearest; a farther one is not needed)."""
SPHERE_TOL_M = 0.005
"""Growth [m] of the checker's own spheres at the path's states that is known free."""


def _axis_trees(S: F64, tool: ToolCalibration, robot: RobotDescription) -> tuple[cKDTree, F64]:
    """The checker's own cover spheres (arm and tool) at the states S (K, 6): a k-d tree
    of their centres and, per centre, its radius plus ``SPHERE_TOL_M``. A ball B(x, ρ)
    lies in one of them grown by the tolerance when its distance to that centre plus ρ
    is within that radius."""
    model = build_sphere_model(tool, robot)
    F = frames_fast(S, robot)  # (8, K, 3, 4)
    keep = np.nonzero(~model.contact & (model.frame > 0))[0]
    pts, rad = [], []
    for f in np.unique(model.frame[keep]):
        s_ = keep[model.frame[keep] == f]
        T = F[f]  # (K, 3, 4)
        c = np.einsum("kij,sj->ksi", T[:, :, :3], model.center_local[s_]) + T[:, None, :, 3]
        pts.append(c.reshape(-1, 3))
        rad.append(np.tile(model.radius[s_], T.shape[0]))
    return cKDTree(np.concatenate(pts)), np.concatenate(rad) + SPHERE_TOL_M


def inverse_poses(T: F64) -> F64:
    """(B, 3, 4) inverses ``[Rᵀ | −Rᵀ t]`` of rigid poses (B, 4, 4)."""
    R = T[:, :3, :3].transpose(0, 2, 1)
    return np.concatenate([R, -(R @ T[:, :3, 3:])], axis=2)
