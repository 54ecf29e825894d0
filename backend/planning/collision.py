"""Batched, conservative collision pre-check of robot + tool against the capture's cloud.

Three stages, each run only on what the previous could not clear:

1. each primitive's bounding sphere against a distance field of the cloud (a voxel
   grid holding, near the cloud, the exact distance from each voxel centre to the
   nearest cloud point, elsewhere ``scipy.ndimage.distance_transform_edt`` bounds), as a
   *lower bound* on the true distance to the nearest cloud point (1-Lipschitz:
   ``d(x) ≥ d(c) − |x − c|``);
2. the primitive's cover spheres against the same bounds (an upper bound inside the
   primitive's inner ball is a certain collision);
3. for spheres still in doubt the exact nearest cloud point (k-d tree, all spheres of
   a batch in one query), then exact point-to-primitive distances for the cloud points
   near the few spheres whose nearest point falls between the primitive's inner ball
   and its cover sphere. The cloud is represented by the centres of a fine voxel grid,
   the grid's half-diagonal added to the margin.

Because the bounds only ever under-estimate distances and the spheres contain their
primitives, no configuration within ``margin_m`` of the cloud is passed as free.
Self-collision is tested the same way between bodies at least three links apart, with
FCL (python-fcl) as the exact stage. Tool bodies may exclude a *contact patch*: cloud
points within ``patch_radius_m`` of the waypoint the probe touches.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.ndimage import distance_transform_edt
from scipy.spatial import cKDTree

from backend.robot import UR10E, RobotDescription, ToolCalibration, load_tool_calibration

from .errors import PlanInputError
from .freespace import FreeSpace
from .geometry import (
    FLANGE,
    Primitive,
    SphereModel,
    build_sphere_model,
    frame_poses,
    frames_fast,
    point_segment_distance,
    points_in_frame,
    segment_distance,
)

F64 = NDArray[np.float64]
SQRT3_2 = float(np.sqrt(3.0) / 2.0)
WORKERS = 1
"""Threads of the k-d tree queries (1: the batches are small and the cores shared)."""


@dataclass(frozen=True)
class DistanceField:
    """Bounds of the distance to a point set, on a voxel grid.

    Attributes:
        origin: (3,) corner of voxel (0, 0, 0) in the base frame [m].
        voxel_m: Voxel edge [m].
        lower: (nx, ny, nz) lower bound of the distance from each voxel centre to the
            point set [m] (exact within ``band_m`` of it).
        upper: (nx, ny, nz) upper bound of the same distance [m].
        lo: (3,) lower corner of the points' bounding box [m].
        hi: (3,) upper corner of the points' bounding box [m].
        band_m: Voxel centres this close to the points hold exact distances [m].
    """

    origin: F64
    voxel_m: float
    lower: NDArray[np.float32]
    upper: NDArray[np.float32]
    lo: F64
    hi: F64
    band_m: float = 0.0

    @property
    def dist(self) -> NDArray[np.float32]:
        return self.lower

    def bounds(self, x: F64) -> tuple[F64, F64]:
        """Lower and upper bounds (...,) of the distance [m] from points (..., 3) to the set.

        ``lower(c) − |x − c|`` and ``upper(c) + |x − c|`` for the voxel centre c of x
        (the nearest boundary voxel outside the grid; the distance is 1-Lipschitz, so any
        c gives valid bounds); the lower bound never below the distance to the points'
        bounding box.
        """
        h = self.voxel_m
        shape = self.lower.shape
        f = (x - self.origin) * (1.0 / h)
        g = np.clip(f, 0.0, np.array(shape, dtype=np.float64) - 1e-9)
        ijk = g.astype(np.int64)  # floor: g >= 0
        # any voxel centre c bounds the distance at x (Lipschitz); outside the grid c is
        # the nearest boundary voxel's
        o = f - ijk - 0.5
        off = np.sqrt(np.einsum("...i,...i->...", o, o)) * h
        flat = (ijk[..., 0] * shape[1] + ijk[..., 1]) * shape[2] + ijk[..., 2]
        lb = self.lower.ravel()[flat] - off
        ub = self.upper.ravel()[flat] + off
        e = np.maximum(np.maximum(self.lo - x, x - self.hi), 0.0)
        box = np.sqrt(np.einsum("...i,...i->...", e, e))
        return np.maximum(lb, box), ub

    def lower_bound(self, x: F64) -> F64:
        """(...,) a lower bound of the distance [m] from points (..., 3) to the point set."""
        return self.bounds(x)[0]

    def upper_bound(self, x: F64) -> F64:
        """(...,) an upper bound of the distance [m] from points (..., 3) to the point set."""
        return self.bounds(x)[1]


def build_distance_field(
    points: ArrayLike,
    *,
    voxel_m: float = 0.01,
    pad_m: float = 0.15,
    band_m: float = 0.0,
    tree: cKDTree | None = None,
) -> DistanceField:
    """Distance field of a point set (N, 3) on a grid covering its box plus ``pad_m``.

    Voxel centres within ``band_m`` (by the voxel EDT) get their exact distance to the
    points from a k-d tree; elsewhere the EDT between occupied voxel centres ± the
    half-diagonal bounds it.
    """
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if P.shape[0] == 0:
        raise PlanInputError("the environment cloud is empty", field="cloud")
    lo, hi = P.min(axis=0), P.max(axis=0)
    origin = lo - pad_m
    shape = np.ceil((hi + pad_m - origin) / voxel_m).astype(int) + 1
    occ = np.zeros(tuple(shape), dtype=bool)
    ijk = np.floor((P - origin) / voxel_m).astype(np.int64)
    occ[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = True
    edt = distance_transform_edt(~occ, sampling=voxel_m).astype(np.float32)
    slack = np.float32(SQRT3_2 * voxel_m)
    lower = np.maximum(edt - slack, 0.0)
    upper = edt + slack
    if band_m > 0:
        near = np.nonzero((edt <= band_m).ravel())[0]
        centres = origin + (np.stack(np.unravel_index(near, edt.shape), axis=1) + 0.5) * voxel_m
        t = tree if tree is not None else cKDTree(P)
        d, _ = t.query(centres, k=1, distance_upper_bound=float(band_m + voxel_m), workers=WORKERS)
        d = np.minimum(d, upper.ravel()[near])
        lower.ravel()[near] = d
        upper.ravel()[near] = d
    return DistanceField(origin, voxel_m, lower, upper, lo, hi, float(band_m))


class CollisionResult(NamedTuple):
    """Outcome of a batch check.

    Attributes:
        collides: (N,) True where a body is within the margin of the cloud or of itself.
        body: (N,) index of a colliding primitive (−1 where free).
        self_collision: (N,) True where the collision is between robot bodies.
    """

    collides: NDArray[np.bool_]
    body: NDArray[np.int64]
    self_collision: NDArray[np.bool_]


class CollisionChecker:
    """Robot + tool against an environment point cloud and itself.

    Args:
        env_points: (N, 3) environment cloud in the base frame [m] (everything the
            capture saw: part, supports, floor).
        tool: Tool calibration or name.
        robot: Arm description.
        margin_m: Safety margin to the environment [m].
        self_margin_m: Safety margin between robot bodies [m].
        voxel_m: Distance-field voxel [m].
        exact_voxel_m: Voxel of the point set used by the exact stage [m]; its
            half-diagonal is added to the margin everywhere (conservative).
        band_m: Voxel centres this close to the cloud hold exact distances [m].
        patch_radius_m: Cloud points this close to the contact waypoint are ignored for
            tool bodies when a patch centre is given [m].
        reach_m: Cloud points farther than this from the base cannot be touched and are
            dropped [m].
        free_space: Free-space carving of the capture's depth image
            (:class:`~backend.planning.freespace.FreeSpace`): space behind the observed
            surface (and past the image's edge, behind the border's depth) counts as
            occupied. ``None``: only the cloud is the environment.
        carve_margin_m: Safety margin to that carved (unseen) space [m]; next to the
            seen surface ``margin_m`` to the cloud still applies.
    """

    def __init__(
        self,
        env_points: ArrayLike,
        *,
        tool: ToolCalibration | str = "cw_probe",
        robot: RobotDescription = UR10E,
        margin_m: float = 0.01,
        self_margin_m: float = 0.005,
        voxel_m: float = 0.01,
        exact_voxel_m: float = 0.003,
        band_m: float = 0.03,
        patch_radius_m: float = 0.035,
        reach_m: float = 1.75,
        free_space: FreeSpace | None = None,
        carve_margin_m: float = 0.0,
    ) -> None:
        if margin_m < 0 or self_margin_m < 0:
            raise PlanInputError("margins must be >= 0 m", field="margin_m")
        self.tool = tool if isinstance(tool, ToolCalibration) else load_tool_calibration(tool)
        self.robot = robot
        self.model: SphereModel = build_sphere_model(self.tool, robot)
        self.margin_m = float(margin_m)
        self.self_margin_m = float(self_margin_m)
        self.patch_radius_m = float(patch_radius_m)
        self.free_space = free_space
        self.carve_margin_m = float(carve_margin_m)
        P = np.asarray(env_points, dtype=np.float64).reshape(-1, 3)
        P = P[np.einsum("ij,ij->i", P, P) < reach_m * reach_m]
        if P.shape[0] == 0:
            P = np.array([[1e3, 1e3, 1e3]])  # nothing within reach: a far sentinel
        ijk = np.floor(P / exact_voxel_m).astype(np.int64)
        base = ijk.min(axis=0)
        ijk -= base
        dims = ijk.max(axis=0) + 1
        occ = np.zeros(int(np.prod(dims)), dtype=bool)
        occ[(ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]] = True
        cells = np.stack(np.unravel_index(np.flatnonzero(occ), tuple(dims)), axis=1) + base
        self.exact_points = (cells + 0.5) * exact_voxel_m
        self.exact_slack = SQRT3_2 * exact_voxel_m
        self._tree = cKDTree(self.exact_points)
        m = self.model
        # Far from the cloud the bounds come from the box; pad the grid for the cover spheres.
        pad = float(m.radius.max()) + margin_m + self.exact_slack + 2 * voxel_m
        self.field = build_distance_field(
            self.exact_points, voxel_m=voxel_m, pad_m=pad, band_m=band_m, tree=self._tree
        )
        self._fcl: Any = None
        prims_ = m.primitives
        # The base link never moves: whatever it stands on (floor, pedestal) it touches in
        # every configuration, so it takes part in self-collision only.
        self._tool_prims = np.array([p.is_tool for p in prims_])
        self._arm_prims = np.array([not p.is_tool and p.frame != 0 for p in prims_])
        self._env_prims = np.array([p.frame != 0 for p in prims_])
        self._prim_spheres = [np.nonzero((m.prim == k) & ~m.contact)[0] for k in range(len(prims_))]
        self._patch_spheres = [
            np.nonzero((m.prim == k) & m.contact)[0] if m.contact[m.prim == k].any() else s_
            for k, s_ in enumerate(self._prim_spheres)
        ]
        self._prim_frame = np.array([p.frame for p in prims_])
        self._prim_geom = {
            "frame": self._prim_frame,
            "T": np.stack([p.T_frame_prim for p in prims_]),
            "capsule": np.array([p.kind == "capsule" for p in prims_]),
            "half_length": np.array([p.half_length for p in prims_]),
            "radius": np.array([p.radius for p in prims_]),
            "half_extents": np.stack([p.half_extents for p in prims_]),
        }
        caps = np.nonzero(self._prim_geom["capsule"])[0]
        self._caps = caps
        self._cap_col = np.full(len(prims_), -1)
        self._cap_col[caps] = np.arange(caps.size)
        ends = []
        for k in caps:
            T = prims_[k].T_frame_prim
            h = prims_[k].half_length
            ends.append([T[:3, 3] - h * T[:3, 2], T[:3, 3] + h * T[:3, 2]])
        self._cap_ends_local = np.array(ends)  # (C, 2, 3) in the capsule's frame
        pairs = m.self_pairs
        cc = self._prim_geom["capsule"][pairs[:, 0]] & self._prim_geom["capsule"][pairs[:, 1]]
        self._pairs_cc = pairs[cc]
        cb = pairs[~cc]
        # capsule first, box second
        swap = ~self._prim_geom["capsule"][cb[:, 0]]
        cb[swap] = cb[swap][:, ::-1]
        self._pairs_cb = cb
        self._cb_caps = np.unique(cb[:, 0])
        self._cb_boxes = {int(a): cb[cb[:, 0] == a, 1] for a in self._cb_caps}
        tool_ids = np.nonzero(self._tool_prims)[0]
        if not np.all(self._prim_frame[cb[:, 1]] == FLANGE):
            raise PlanInputError("self-collision boxes must be tool bodies", field="tool")
        tc = m.bound_center[tool_ids].mean(axis=0) if tool_ids.size else np.zeros(3)
        self._tool_center = tc
        self._tool_radius = (
            float(
                np.max(
                    np.linalg.norm(m.bound_center[tool_ids] - tc, axis=1) + m.bound_radius[tool_ids]
                )
            )
            if tool_ids.size
            else 0.0
        )
        self.stats = {
            "configs": 0,
            "stage2": 0,
            "stage3_spheres": 0,
            "stage3_exact_spheres": 0,
            "self_exact": 0,
            "carved": 0,
        }

    @property
    def body_names(self) -> tuple[str, ...]:
        return self.model.names

    # -- geometry of a batch -----------------------------------------------------------
    def _bound_centres(self, T: F64, prims: NDArray[np.int64]) -> F64:
        """(N, len(prims), 3) bounding-sphere centres of primitives."""
        m = self.model
        out = np.empty((T.shape[1], prims.size, 3))
        pf = self._prim_frame[prims]
        for f in np.unique(pf):
            sel = pf == f
            out[:, sel] = points_in_frame(T[f], m.bound_center[prims[sel]])
        return out

    # -- environment ------------------------------------------------------------------
    def _env(
        self,
        T: F64,
        prim_mask: NDArray[np.bool_],
        patch: F64 | None,
        bc_all: F64 | None = None,
    ) -> tuple[NDArray[np.bool_], NDArray[np.int64]]:
        m = self.model
        n = T.shape[1]
        prims = np.nonzero(prim_mask)[0]
        slack = self.exact_slack
        margin = self.margin_m + slack
        bc = bc_all[:, prims] if bc_all is not None else self._bound_centres(T, prims)
        lb1, _ = self.field.bounds(bc)
        doubt = lb1 <= m.bound_radius[prims] + margin
        fs = self.free_space
        carve: NDArray[np.bool_] | None = None
        if fs is not None:
            # stage 0: bounding spheres against the space behind the observed depth
            carve = fs.hits(bc, m.bound_radius[prims] + self.carve_margin_m)
            doubt |= carve
        use_patch = patch is not None and self.patch_radius_m > 0
        collides = np.zeros(n, dtype=bool)
        body = np.full(n, -1, dtype=np.int64)
        if not doubt.any():
            return collides, body
        self.stats["stage2"] += int(doubt.any(axis=1).sum())
        # stage 2: the cover spheres of every (configuration, primitive) in doubt
        cand: list[tuple[Any, ...]] = []
        for col in np.nonzero(doubt.any(axis=0))[0]:
            k = int(prims[col])
            rows = np.nonzero(doubt[:, col] & ~collides)[0]
            if rows.size == 0:
                continue
            patched = use_patch and m.primitives[k].is_tool
            sph = self._patch_spheres[k] if patched else self._prim_spheres[k]
            c = points_in_frame(T[self._prim_frame[k]][rows], m.center_local[sph])  # (r, s, 3)
            lb, ub = self.field.bounds(c)
            reach = m.radius[sph] + margin
            flag = lb <= reach
            if carve is not None and fs is not None and carve[rows, col].any():
                # a cover sphere reaching behind the observed surface: collision (tool
                # spheres next to the contact patch: the part of their reach outside it)
                if patched:
                    assert patch is not None
                    cc_ = c.reshape(-1, 3)
                    rr_ = np.broadcast_to(m.radius[sph] + self.carve_margin_m, c.shape[:2]).reshape(
                        -1
                    )
                    ww = np.repeat(patch[rows], sph.size, axis=0)
                    qc_, qr_, empty_ = self._crescent(cc_, rr_, ww)
                    hit_c: NDArray[np.bool_] = np.asarray(fs.hits(qc_, qr_) & ~empty_).reshape(
                        c.shape[:2]
                    )
                else:
                    hit_c = fs.hits(c, m.radius[sph] + self.carve_margin_m)
                hit_r: NDArray[np.bool_] = np.asarray(hit_c.any(axis=1))
                collides[rows[hit_r]] = True
                body[rows[hit_r]] = k
                flag &= ~hit_r[:, None]
                self.stats["carved"] += int(hit_r.sum())
            if not patched:
                # a cloud point inside the primitive's inner ball: certain collision
                sure: NDArray[np.bool_] = np.any(
                    ub + slack <= m.inner_radius[sph] + self.margin_m, axis=1
                )
                collides[rows[sure]] = True
                body[rows[sure]] = k
                flag &= ~sure[:, None]
            ri, si = np.nonzero(flag)
            if ri.size == 0:
                continue
            cc, rr = c[ri, si], reach[si]
            qc, qr = cc, rr
            if patched:
                assert patch is not None
                qc, qr, empty = self._crescent(cc, rr, patch[rows[ri]])
                keep = ~empty & (self.field.bounds(qc)[0] <= qr)
                ri, si, cc, qc, qr = ri[keep], si[keep], cc[keep], qc[keep], qr[keep]
            cand.append((rows[ri], sph[si], cc, lb[ri, si], qc, qr, np.full(ri.size, patched)))
        if not cand:
            return collides, body
        ci, sph, c, lb, qc, qr, tp = (np.concatenate(x) for x in zip(*cand, strict=True))
        keep = ~collides[ci]
        ci, sph, c, lb, qc, qr, tp = (x[keep] for x in (ci, sph, c, lb, qc, qr, tp))
        if ci.size == 0:
            return collides, body
        # stage 3a: the exact nearest cloud point of every sphere in doubt at once (for
        # tool spheres next to the contact patch: of the part of their reach outside it)
        self.stats["stage3_spheres"] += int(ci.size)
        r = m.radius[sph]
        d, _ = self._tree.query(qc, k=1, distance_upper_bound=float(qr.max()), workers=WORKERS)
        owner = m.prim[sph]
        in_reach = d <= qr
        sure = in_reach & ~tp & (d + slack <= m.inner_radius[sph] + self.margin_m)
        collides[ci[sure]] = True
        body[ci[sure]] = owner[sure]
        sel = in_reach & ~sure & ~collides[ci]
        ci, sph, c, r, lb = ci[sel], sph[sel], c[sel], r[sel], lb[sel]
        if ci.size == 0:
            return collides, body
        # stage 3b: exact distances from nearby cloud points to the primitive itself, the
        # most doubtful sphere of every configuration first so that most collisions
        # are settled before the rest of their spheres are looked at.
        order = np.lexsort((lb, ci))
        ci, sph, c, r = ci[order], sph[order], c[order], r[order]
        first = np.r_[0, np.nonzero(np.diff(ci))[0] + 1]
        rank = np.arange(ci.size) - np.repeat(first, np.diff(np.r_[first, ci.size]))
        for k in range(int(rank.max()) + 1):
            sel = (rank == k) & ~collides[ci]
            if not sel.any():
                continue
            self._exact(T, ci[sel], sph[sel], c[sel], r[sel], patch, collides, body)
        return collides, body

    def _crescent(self, c: F64, reach: F64, w: F64) -> tuple[F64, F64, NDArray[np.bool_]]:
        """A ball containing the part of B(c, reach) outside the patch ball about w.

        The part of B(c, ρ) outside the patch ball B(w, ρ_p) lies in the cap of B(c, ρ)
        beyond the plane of the two spheres' intersection circle; when that plane is on
        the far side of c the cap is inside the ball about the circle's centre with the
        circle's radius, smaller than ρ and farther from the patch.

        Returns:
            Centres (K, 3), radii (K,), and (K,) True where B(c, ρ) lies inside the patch
            (nothing outside it to test).
        """
        rp = self.patch_radius_m
        v = c - w
        a = np.sqrt(np.einsum("ij,ij->i", v, v))
        a_ = np.maximum(a, 1e-12)
        x0 = (a * a + rp * rp - reach * reach) / (2.0 * a_)
        h2 = rp * rp - x0 * x0
        cap = (x0 >= a) & (h2 > 0) & (a > 1e-9)
        centre = np.where(cap[:, None], w + (x0 / a_)[:, None] * v, c)
        rad = np.where(cap, np.sqrt(np.maximum(h2, 0.0)), reach)
        return centre, rad, a + reach <= rp

    def _exact(
        self,
        T: F64,
        ci: NDArray[np.int64],
        spheres: NDArray[np.int64],
        c: F64,
        r: F64,
        patch: F64 | None,
        collides: NDArray[np.bool_],
        body: NDArray[np.int64],
    ) -> None:
        m = self.model
        self.stats["stage3_exact_spheres"] += int(ci.size)
        reach = r + self.margin_m + self.exact_slack
        nbrs = self._tree.query_ball_point(c, reach, workers=WORKERS)
        lens = np.fromiter((len(x) for x in nbrs), dtype=np.int64, count=len(nbrs))
        if lens.sum() == 0:
            return
        flat = np.fromiter(
            itertools.chain.from_iterable(nbrs), dtype=np.int64, count=int(lens.sum())
        )
        pair = np.repeat(np.arange(ci.size), lens)
        owner = m.prim[spheres]
        pts = self.exact_points[flat]
        d = self._prim_distance(T, ci, owner, pair, pts)
        if patch is not None and self.patch_radius_m > 0:
            tool = self._tool_prims[owner[pair]]
            in_patch = np.linalg.norm(pts - patch[ci[pair]], axis=1) <= self.patch_radius_m
            d[tool & in_patch] = np.inf
        hit = d <= self.margin_m + self.exact_slack
        hp = pair[hit]
        collides[ci[hp]] = True
        body[ci[hp]] = owner[hp]

    def _prim_pose(self, T: F64, ci: NDArray[np.int64], owner: NDArray[np.int64]) -> F64:
        """(K, 3, 4) base-frame poses of primitives ``owner`` in configurations ``ci``."""
        g = self._prim_geom
        Tf = T[g["frame"][owner], ci]  # (K, 3, 4)
        P = g["T"][owner]
        out = np.empty_like(Tf)
        out[:, :, :3] = np.einsum("kij,kjl->kil", Tf[:, :, :3], P[:, :3, :3])
        out[:, :, 3] = np.einsum("kij,kj->ki", Tf[:, :, :3], P[:, :3, 3]) + Tf[:, :, 3]
        return out

    def _prim_distance(
        self,
        T: F64,
        ci: NDArray[np.int64],
        owner: NDArray[np.int64],
        pair: NDArray[np.int64],
        pts: F64,
    ) -> F64:
        """Exact distances (F,) from points to the primitive of their (config, sphere) pair."""
        g = self._prim_geom
        Tp = self._prim_pose(T, ci, owner)
        R, t = Tp[pair, :, :3], Tp[pair, :, 3]
        local = np.einsum("fji,fj->fi", R, pts - t)
        o = owner[pair]
        cap = g["capsule"][o]
        z = np.clip(local[:, 2], -g["half_length"][o], g["half_length"][o])
        axial = local.copy()
        axial[:, 2] -= z
        d_cap = np.linalg.norm(axial, axis=1) - g["radius"][o]
        d_box = np.linalg.norm(np.maximum(np.abs(local) - g["half_extents"][o], 0.0), axis=1)
        return np.asarray(np.where(cap, d_cap, d_box))

    # -- self -------------------------------------------------------------------------
    def _self(self, T: F64, bc: F64) -> tuple[NDArray[np.bool_], NDArray[np.int64]]:
        m = self.model
        n = T.shape[1]
        g = self._prim_geom
        collides = np.zeros(n, dtype=bool)
        body = np.full(n, -1, dtype=np.int64)
        sm = self.self_margin_m
        # capsule–capsule: bounding spheres, then the exact segment distance
        A, B = self._pairs_cc[:, 0], self._pairs_cc[:, 1]
        d = np.linalg.norm(bc[:, A] - bc[:, B], axis=-1)
        ci, pi = np.nonzero(d <= m.bound_radius[A] + m.bound_radius[B] + sm)
        ends: F64 | None = None
        if ci.size:
            ends = self._cap_ends(T)
            a, b = A[pi], B[pi]
            ea, eb = ends[ci, self._cap_col[a]], ends[ci, self._cap_col[b]]
            dd = segment_distance(ea[:, 0], ea[:, 1], eb[:, 0], eb[:, 1])
            hit = dd - g["radius"][a] - g["radius"][b] <= sm
            collides[ci[hit]] = True
            body[ci[hit]] = a[hit]
        # capsule–box: the tool's bounding sphere against the capsule's segment, then each
        # box's bounding sphere, then the box's cover spheres, then FCL
        if ends is None:
            ends = self._cap_ends(T)
        caps_b = self._cb_caps
        tc = points_in_frame(T[FLANGE], self._tool_center[None])[:, 0]  # (N, 3)
        ea = ends[:, self._cap_col[caps_b]]  # (N, K, 2, 3)
        n_k = caps_b.size
        dt = (
            point_segment_distance(
                np.repeat(tc, n_k, axis=0), ea[:, :, 0].reshape(-1, 3), ea[:, :, 1].reshape(-1, 3)
            ).reshape(n, n_k)
            - g["radius"][caps_b]
        )
        near_tool = (dt <= self._tool_radius + sm) & ~collides[:, None]
        cis, as_, bs = [], [], []
        for col in np.nonzero(near_tool.any(axis=0))[0]:
            a = int(caps_b[col])
            rows = np.nonzero(near_tool[:, col])[0]
            boxes = self._cb_boxes[a]
            e = ends[rows, self._cap_col[a]]  # (r, 2, 3)
            nb = boxes.size
            dd = (
                point_segment_distance(
                    bc[rows][:, boxes].reshape(-1, 3),
                    np.repeat(e[:, 0], nb, axis=0),
                    np.repeat(e[:, 1], nb, axis=0),
                ).reshape(rows.size, nb)
                - g["radius"][a]
            )
            ri, bi = np.nonzero(dd <= m.bound_radius[boxes] + sm)
            cis.append(rows[ri])
            as_.append(np.full(ri.size, a))
            bs.append(boxes[bi])
        if not cis:
            return collides, body
        ci, a, b = np.concatenate(cis), np.concatenate(as_), np.concatenate(bs)
        if ci.size == 0:
            return collides, body
        ea = ends[ci, self._cap_col[a]]
        sph_of = self._prim_spheres
        cnt = np.array([sph_of[k].size for k in b])
        rep = np.repeat(np.arange(ci.size), cnt)
        sidx = np.concatenate([sph_of[k] for k in b])
        Tf = T[g["frame"][b[rep]], ci[rep]]  # cover spheres are stored in their frame
        centre = np.einsum("fij,fj->fi", Tf[:, :, :3], m.center_local[sidx]) + Tf[:, :, 3]
        dd = (
            point_segment_distance(centre, ea[rep, 0], ea[rep, 1])
            - g["radius"][a[rep]]
            - m.radius[sidx]
        )
        doubt = np.zeros(ci.size, dtype=bool)
        doubt[rep[dd <= sm]] = True
        for q in np.nonzero(doubt)[0]:
            i = int(ci[q])
            if collides[i]:
                continue
            self.stats["self_exact"] += 1
            if self._fcl_distance(T[:, i], int(a[q]), int(b[q])) <= sm:
                collides[i] = True
                body[i] = int(a[q])
        return collides, body

    def _cap_ends(self, T: F64) -> F64:
        """(N, C, 2, 3) capsule segment end points in the base frame."""
        caps = self._caps
        out = np.empty((T.shape[1], caps.size, 2, 3))
        pf = self._prim_frame[caps]
        for f in np.unique(pf):
            sel = np.nonzero(pf == f)[0]
            pts = points_in_frame(T[f], self._cap_ends_local[sel].reshape(-1, 3))
            out[:, sel] = pts.reshape(T.shape[1], sel.size, 2, 3)
        return out

    def _fcl_distance(self, T: F64, a: int, b: int) -> float:
        """Exact distance between primitives a and b; T (8, 3, 4) the frame poses."""
        import fcl

        if self._fcl is None:
            self._fcl = [fcl_geometry(p) for p in self.model.primitives]
        objs = []
        for k in (a, b):
            p = self.model.primitives[k]
            Tk = T[p.frame][:, :3] @ p.T_frame_prim[:3, :3]
            tk = T[p.frame][:, :3] @ p.T_frame_prim[:3, 3] + T[p.frame][:, 3]
            objs.append(fcl.CollisionObject(self._fcl[k], fcl.Transform(Tk, tk)))
        res = fcl.DistanceResult()
        return float(fcl.distance(objs[0], objs[1], fcl.DistanceRequest(), res))

    # -- public -----------------------------------------------------------------------
    def check(
        self,
        q: ArrayLike,
        *,
        patch_centers: ArrayLike | None = None,
        tool_env: bool = True,
        self_check: bool = True,
        chunk: int = 4096,
    ) -> CollisionResult:
        """Check configurations (N, 6) [rad].

        Args:
            q: Joint configurations.
            patch_centers: (N, 3) contact waypoint per configuration; cloud points
                within ``patch_radius_m`` of it are ignored for tool bodies.
            tool_env: Test tool bodies against the cloud (off when the caller checks the
                tool pose once per waypoint with :meth:`check_tool`).
            self_check: Test self-collision.
            chunk: Configurations per vectorised batch.
        """
        Q = np.asarray(q, dtype=np.float64).reshape(-1, 6)
        patch = (
            None
            if patch_centers is None
            else np.asarray(patch_centers, dtype=np.float64).reshape(-1, 3)
        )
        n = Q.shape[0]
        out_c = np.zeros(n, dtype=bool)
        out_b = np.full(n, -1, dtype=np.int64)
        out_s = np.zeros(n, dtype=bool)
        mask = self._env_prims if tool_env else self._arm_prims
        all_prims = np.arange(len(self.model.primitives))
        for s in range(0, n, chunk):
            T = frames_fast(Q[s : s + chunk], self.robot)
            bc = self._bound_centres(T, all_prims)
            pc = None if patch is None else patch[s : s + chunk]
            c, b = self._env(T, mask, pc, bc)
            if self_check:
                sc, sb = self._self(T, bc)
                new = sc & ~c
                b[new] = sb[new]
                out_s[s : s + chunk] = new
                c |= sc
            out_c[s : s + chunk], out_b[s : s + chunk] = c, b
        self.stats["configs"] += n
        return CollisionResult(out_c, out_b, out_s)

    def check_tool(
        self, T_base_flange: ArrayLike, *, patch_centers: ArrayLike | None = None
    ) -> CollisionResult:
        """Tool bodies only, at flange poses (N, 4, 4), against the cloud (no self test)."""
        Tf = np.asarray(T_base_flange, dtype=np.float64).reshape(-1, 4, 4)
        T = np.broadcast_to(np.eye(4)[:3], (8, Tf.shape[0], 3, 4)).copy()
        T[FLANGE] = Tf[:, :3]
        patch = (
            None
            if patch_centers is None
            else np.asarray(patch_centers, dtype=np.float64).reshape(-1, 3)
        )
        c, b = self._env(T, self._tool_prims, patch)
        return CollisionResult(c, b, np.zeros_like(c))

    def free(self, q: ArrayLike, **kwargs: Any) -> NDArray[np.bool_]:
        """(N,) True where configurations are collision-free (see :meth:`check`)."""
        return ~self.check(q, **kwargs).collides


def fcl_geometry(p: Primitive) -> Any:
    """The python-fcl shape of a primitive (in its own pose, see ``T_frame_prim``)."""
    import fcl

    if p.kind == "capsule":
        return fcl.Capsule(p.radius, 2.0 * p.half_length)
    return fcl.Box(*(2.0 * p.half_extents))


class FclRobot:
    """Exact robot + tool geometry in python-fcl, for ground truth and baselines.

    Args:
        tool: Tool calibration or name.
        robot: Arm description.
    """

    def __init__(
        self, tool: ToolCalibration | str = "cw_probe", robot: RobotDescription = UR10E
    ) -> None:
        import fcl

        cal = tool if isinstance(tool, ToolCalibration) else load_tool_calibration(tool)
        self.robot = robot
        self.model = build_sphere_model(cal, robot)
        self.objects = [
            fcl.CollisionObject(fcl_geometry(p), fcl.Transform()) for p in self.model.primitives
        ]
        self._fcl: Any = fcl

    def set_configuration(self, q: ArrayLike) -> None:
        """Pose every body for one configuration (6,) [rad]."""
        fcl = self._fcl
        T = frame_poses(np.asarray(q, dtype=np.float64).reshape(1, 6), self.robot)[0]
        for o, p in zip(self.objects, self.model.primitives, strict=True):
            Tk = T[p.frame] @ p.T_frame_prim
            o.setTransform(fcl.Transform(Tk[:3, :3], Tk[:3, 3]))

    def min_distance(self, env: list[Any], *, arm_only: bool = False) -> float:
        """Smallest distance [m] from any body to any environment object (≤ 0 in contact)."""
        fcl = self._fcl
        best = np.inf
        for o, p in zip(self.objects, self.model.primitives, strict=True):
            if arm_only and p.is_tool:
                continue
            for e in env:
                res = fcl.DistanceResult()
                best = min(best, fcl.distance(o, e, fcl.DistanceRequest(), res))
        return float(best)

    def collides(self, env: list[Any], *, margin_m: float = 0.0) -> bool:
        """True when any body touches (or comes within ``margin_m`` of) the environment."""
        fcl = self._fcl
        for o in self.objects:
            for e in env:
                if margin_m > 0:
                    res = fcl.DistanceResult()
                    if fcl.distance(o, e, fcl.DistanceRequest(), res) <= margin_m:
                        return True
                elif fcl.collide(o, e, fcl.CollisionRequest(), fcl.CollisionResult()):
                    return True
        return False


def fcl_mesh(vertices: ArrayLike, triangles: ArrayLike) -> Any:
    """A python-fcl collision object (BVH) of a triangle mesh in the base frame."""
    import fcl

    m = fcl.BVHModel()
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(triangles, dtype=np.int64)
    m.beginModel(V.shape[0], F.shape[0])
    m.addSubModel(V, F)
    m.endModel()
    return fcl.CollisionObject(m, fcl.Transform())
