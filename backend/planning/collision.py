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
from typing import Any, NamedTuple, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.ndimage import distance_transform_edt
from scipy.spatial import cKDTree

from backend.robot import UR10E, RobotDescription, ToolCalibration, load_tool_calibration

from .errors import PlanInputError
from .geometry import (
    FLANGE,
    Primitive,
    SphereModel,
    ball_outside_ball,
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


PATCH_SLAB_M = 0.006
"""Half thickness [m] of the contacted surface inside the contact patch: cloud points
in the patch farther than this from the plane through its centre normal to the tool
axis are obstacles to the tool (curvature at 35 mm from the contact point stays within
it down to 0.15 m radius, with the camera's noise)."""
EXACT_CHUNK = 1_000_000
"""Most point pairs measured at once in the exact stage (bounds its memory)."""


class Occupancy(Protocol):
    """Space held occupied though no cloud point is there (see
    :class:`backend.planning.environment.UnseenSpace`)."""

    def hits(self, x: ArrayLike, radius: ArrayLike) -> NDArray[np.bool_]:
        """(...,) True where balls (centres (..., 3) [m], radii (...,) [m]) may reach it."""
        ...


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
        cloud_in_view: ``env_points`` are the points of the depth image ``free_space``
            holds (its ``clear`` test then bounds the distance to the cloud too, and no
            distance field is built).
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
        free_space: Occupancy | None = None,
        carve_margin_m: float = 0.0,
        cloud_in_view: bool = False,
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
        cell_ids = np.flatnonzero(occ)
        cells = np.stack(np.unravel_index(cell_ids, tuple(dims)), axis=1) + base
        self.exact_points = (cells + 0.5) * exact_voxel_m
        self.exact_slack = SQRT3_2 * exact_voxel_m
        # the cloud's own points grouped by voxel: the last stage measures to them
        key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
        order = np.argsort(key, kind="stable")
        self.points = P[order]
        bounds = np.searchsorted(key[order], np.r_[cell_ids, cell_ids[-1] + 1])
        self._voxel_start: NDArray[np.int64] = np.asarray(bounds, dtype=np.int64)
        vs = self._voxel_start
        self._voxel_mean = np.add.reduceat(self.points, vs[:-1], axis=0) / np.diff(vs)[:, None]
        self._tree = cKDTree(self.exact_points)
        m = self.model
        self._image_mode = bool(cloud_in_view) and hasattr(free_space, "clear")
        self.field: DistanceField | None = None
        if not self._image_mode:
            # far from the cloud the bounds come from the box; pad for the cover spheres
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
        # bodies the unseen-space policy does not test (the robot's own zone)
        exempt = int(getattr(free_space, "exempt_frames", -1))
        self._carve_prims = np.array([p.frame > exempt for p in prims_])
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
    def _clear(self, x: F64, r: F64) -> NDArray[np.bool_]:
        """(...,) True where balls (centres (..., 3), radii (...,)) are certainly farther
        than the margin from the cloud and clear of space the policy holds occupied.

        With the capture's depth image (``cloud_in_view``) one image test of the ball
        grown by the margin settles both: in front of every depth of its footprint it
        holds no cloud point. Otherwise the cloud's distance field, then the policy.
        """
        fs = self.free_space
        if self._image_mode:
            return np.asarray(fs.clear(x, r, self.margin_m))  # type: ignore[union-attr]
        assert self.field is not None
        lb, _ = self.field.bounds(x)
        ok = np.asarray(lb > r + self.margin_m + self.exact_slack)
        if fs is not None and ok.any():
            flat = ok.reshape(-1)
            i = np.nonzero(flat)[0]
            xs = np.asarray(x).reshape(-1, 3)[i]
            flat[i] = ~fs.hits(xs, np.asarray(r).reshape(-1)[i] + self.carve_margin_m)
        return ok

    def _env(
        self,
        T: F64,
        prim_mask: NDArray[np.bool_],
        patch: F64 | None,
        bc_all: F64 | None = None,
    ) -> tuple[NDArray[np.bool_], NDArray[np.int64]]:
        """Bodies ``prim_mask`` against the cloud and the unseen-space policy; tool bodies
        also against the points of the contact patch off its surface
        (:meth:`_patch_intruders`)."""
        collides, body = self._env_cloud(T, prim_mask, patch, bc_all)
        if patch is not None and self.patch_radius_m > 0 and (prim_mask & self._tool_prims).any():
            self._patch_intruders(T, prim_mask & self._tool_prims, patch, collides, body)
        return collides, body

    def _patch_intruders(
        self,
        T: F64,
        tool_mask: NDArray[np.bool_],
        patch: F64,
        collides: NDArray[np.bool_],
        body: NDArray[np.int64],
    ) -> None:
        """Tool bodies against the cloud's points inside the contact patch that are not
        on the contacted surface: farther than ``PATCH_SLAB_M`` from the plane through
        the patch centre normal to the tool's axis (a table seen through a hole next to
        the contact point, a step, the floor). Sets ``collides``/``body`` in place.

        The cloud is taken as the means of its points per exact voxel (3 mm) here: the
        camera's noise on a glossy surface (σ up to ~5 mm) would otherwise put single
        points of the contacted surface off it; the mean of a voxel of a surface lies
        on it to σ/√n."""
        live = np.nonzero(~collides)[0]
        if live.size == 0:
            return
        R = self.patch_radius_m
        w = patch[live]
        n = T[FLANGE][live, :, :3] @ self.tool.T_flange_tcp[:3, 2]  # (L, 3) tool axes
        nb = self._tree.query_ball_point(w, R + self.exact_slack, workers=WORKERS)
        lens = np.fromiter((len(x) for x in nb), dtype=np.int64, count=len(nb))
        if lens.sum() == 0:
            return
        vox = np.fromiter(itertools.chain.from_iterable(nb), dtype=np.int64, count=int(lens.sum()))
        row = np.repeat(np.arange(live.size), lens)
        P = self._voxel_mean[vox]
        d = P - w[row]
        keep = (np.einsum("ij,ij->i", d, d) <= R * R) & (
            np.abs(np.einsum("ij,ij->i", d, n[row])) > PATCH_SLAB_M
        )
        if not keep.any():
            return
        row, P = row[keep], P[keep]
        for k in np.nonzero(tool_mask)[0]:
            owner = np.full(live.size, k)
            Tp = self._prim_pose(T, live, owner)
            hit = np.unique(row[self._prim_distance(Tp, owner, row, P) <= self.margin_m])
            hit = hit[~collides[live[hit]]]
            collides[live[hit]] = True
            body[live[hit]] = k

    def _env_cloud(
        self,
        T: F64,
        prim_mask: NDArray[np.bool_],
        patch: F64 | None,
        bc_all: F64 | None = None,
    ) -> tuple[NDArray[np.bool_], NDArray[np.int64]]:
        """Bodies ``prim_mask`` against the cloud and the unseen-space policy.

        Args:
            T: (8, N, 3, 4) frame poses.
            prim_mask: (P,) bodies to test.
            patch: (N, 3) contact points (tool bodies ignore the cloud near them) or None.
            bc_all: (N, P, 3) bounding-sphere centres of all bodies, if already known.

        Returns:
            ``(collides (N,), body (N,))``, body −1 where free.
        """
        m = self.model
        n = T.shape[1]
        prims = np.nonzero(prim_mask)[0]
        bc = bc_all[:, prims] if bc_all is not None else self._bound_centres(T, prims)
        collides = np.zeros(n, dtype=bool)
        body = np.full(n, -1, dtype=np.int64)
        # stage 1: each body's bounding sphere; a clear one needs nothing more
        radii = np.broadcast_to(m.bound_radius[prims], bc.shape[:2])
        doubt = ~self._clear(bc, radii)
        if not doubt.any():
            return collides, body
        self.stats["stage2"] += int(doubt.any(axis=1).sum())
        fs = self.free_space
        use_patch = patch is not None and self.patch_radius_m > 0
        pad = self.margin_m + self.exact_slack
        # stage 2: the cover spheres of every (configuration, body) in doubt
        found: list[tuple[NDArray[np.int64], NDArray[np.int64], F64, F64, F64, NDArray[np.bool_]]]
        found = []
        for col in np.nonzero(doubt.any(axis=0))[0]:
            k = int(prims[col])
            rows = np.nonzero(doubt[:, col] & ~collides)[0]
            if rows.size == 0:
                continue
            patched = use_patch and bool(self._tool_prims[k])
            sph = self._patch_spheres[k] if patched else self._prim_spheres[k]
            c = points_in_frame(T[self._prim_frame[k]][rows], m.center_local[sph])
            shape = c.shape[:2]  # (rows, spheres)
            cf = c.reshape(-1, 3)
            rad = np.tile(m.radius[sph], rows.size)
            carve_empty: NDArray[np.bool_] | None = None
            if patched:
                assert patch is not None
                w = np.repeat(patch[rows], sph.size, axis=0)
                # what each sphere reaches outside the contact patch, margin included
                qc, qr, empty = ball_outside_ball(cf, rad + pad, w, self.patch_radius_m)
                open_ = ~empty
                i = np.nonzero(open_)[0]
                open_[i] = ~self._clear(qc[i], np.maximum(qr[i] - pad, 0.0))
                carve_c, carve_r, carve_empty = ball_outside_ball(
                    cf, rad + self.carve_margin_m, w, self.patch_radius_m
                )
            else:
                qc, qr = cf, rad + pad
                open_ = ~self._clear(cf, rad)
                carve_c, carve_r = cf, rad + self.carve_margin_m
            if fs is not None and self._carve_prims[k] and open_.any():
                # a cover sphere reaching space the policy holds occupied: a collision
                i = np.nonzero(open_)[0]
                if carve_empty is not None:
                    i = i[~carve_empty[i]]
                hit = np.zeros(cf.shape[0], dtype=bool)
                hit[i] = fs.hits(carve_c[i], carve_r[i])
                hit_r = hit.reshape(shape).any(axis=1)
                collides[rows[hit_r]] = True
                body[rows[hit_r]] = k
                self.stats["carved"] += int(hit_r.sum())
                open_ &= ~np.repeat(hit_r, sph.size)
            f = np.nonzero(open_)[0]
            if f.size:
                ri = f // sph.size
                found.append(
                    (rows[ri], sph[f % sph.size], cf[f], qc[f], qr[f], np.full(f.size, patched))
                )
        if not found:
            return collides, body
        ci, sph, c, qc, qr, tp = (np.concatenate(x) for x in zip(*found, strict=True))
        keep = ~collides[ci]
        ci, sph, c, qc, qr, tp = (x[keep] for x in (ci, sph, c, qc, qr, tp))
        if ci.size == 0:
            return collides, body
        # stage 3a: the nearest cloud voxel of every sphere in doubt at once (for tool
        # spheres next to the contact patch: of the part of their reach outside it)
        self.stats["stage3_spheres"] += int(ci.size)
        slack = self.exact_slack
        d, _ = self._tree.query(qc, k=1, distance_upper_bound=float(qr.max()), workers=WORKERS)
        owner = m.prim[sph]
        in_reach = d <= qr
        sure = in_reach & ~tp & (d + slack <= m.inner_radius[sph] + self.margin_m)
        collides[ci[sure]] = True
        body[ci[sure]] = owner[sure]
        sel = in_reach & ~sure & ~collides[ci]
        if not sel.any():
            return collides, body
        lb = d[sel] - qr[sel]
        ci, sph, c = ci[sel], sph[sel], c[sel]
        r = m.radius[sph]
        # stage 3b: exact distances from the cloud's points near them to the body itself,
        # the sphere nearest the cloud of every configuration first so that most
        # collisions are settled before the rest of their spheres are looked at
        order = np.lexsort((lb, ci))
        ci, sph, c, r = ci[order], sph[order], c[order], r[order]
        first = np.r_[0, np.nonzero(np.diff(ci))[0] + 1]
        rank = np.arange(ci.size) - np.repeat(first, np.diff(np.r_[first, ci.size]))
        for k in range(int(rank.max()) + 1):
            s_ = (rank == k) & ~collides[ci]
            if s_.any():
                self._exact(T, ci[s_], sph[s_], c[s_], r[s_], patch, collides, body)
        return collides, body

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
        # every cloud point of the voxels found (the voxel centres' slack is gone here),
        # in chunks of whole spheres of at most EXACT_CHUNK point pairs
        vs = self._voxel_start
        cnt = vs[flat + 1] - vs[flat]
        sph_of = np.repeat(np.arange(ci.size), lens)
        per_sphere = np.bincount(sph_of, weights=cnt, minlength=ci.size).astype(np.int64)
        voxel_end = np.cumsum(lens)
        pair_end = np.cumsum(per_sphere)
        owner = m.prim[spheres]
        Tp = self._prim_pose(T, ci, owner)
        a = 0
        while a < ci.size:
            b = int(np.searchsorted(pair_end, pair_end[a] - per_sphere[a] + EXACT_CHUNK, "right"))
            b = max(b, a + 1)
            live = ~collides[ci[a:b]]
            if live.any():
                v0 = int(voxel_end[a] - lens[a])
                fl, cn = flat[v0 : voxel_end[b - 1]], cnt[v0 : voxel_end[b - 1]]
                keep = np.repeat(live, lens[a:b])
                fl, cn = fl[keep], cn[keep]
                local_sph = np.nonzero(live)[0] + a
                pair = np.repeat(np.repeat(local_sph, lens[local_sph]), cn)
                first = np.repeat(vs[fl], cn)
                idx = first + np.arange(first.size) - np.repeat(np.cumsum(cn) - cn, cn)
                pts = self.points[idx]
                d = self._prim_distance(Tp, owner, pair, pts)
                if patch is not None and self.patch_radius_m > 0:
                    tool = self._tool_prims[owner[pair]]
                    near = np.linalg.norm(pts - patch[ci[pair]], axis=1) <= self.patch_radius_m
                    d[tool & near] = np.inf
                hp = pair[d <= self.margin_m]
                collides[ci[hp]] = True
                body[ci[hp]] = owner[hp]
            a = b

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
        self, Tp: F64, owner: NDArray[np.int64], pair: NDArray[np.int64], pts: F64
    ) -> F64:
        """Exact distances (F,) from points (F, 3) to the primitive of their sphere
        ``pair`` (F,), the primitives' poses (K, 3, 4) and owners (K,) given per sphere."""
        g = self._prim_geom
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
