"""Batched, conservative collision pre-check of robot + tool against the capture's cloud.

Three stages, each run only on what the previous could not clear:

1. each primitive's bounding sphere against a Euclidean distance field of the cloud
   (``scipy.ndimage.distance_transform_edt`` on a voxel grid), as a *lower bound* on
   the true distance to the nearest cloud point;
2. the primitive's cover spheres against the same bound;
3. exact point-to-primitive distances for the cloud points (voxel centres of a fine
   grid, the grid's half-diagonal added to the margin) near each sphere still in doubt.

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
from .geometry import (
    FLANGE,
    Primitive,
    SphereModel,
    build_sphere_model,
    frame_poses,
    transform_local,
)

F64 = NDArray[np.float64]
SQRT3_2 = float(np.sqrt(3.0) / 2.0)


@dataclass(frozen=True)
class DistanceField:
    """Lower bound of the distance to a point set, on a voxel grid.

    Attributes:
        origin: (3,) corner of voxel (0, 0, 0) in the base frame [m].
        voxel_m: Voxel edge [m].
        dist: (nx, ny, nz) distance from each voxel centre to the nearest occupied
            voxel centre [m].
        lo: (3,) lower corner of the points' bounding box [m].
        hi: (3,) upper corner of the points' bounding box [m].
    """

    origin: F64
    voxel_m: float
    dist: NDArray[np.float32]
    lo: F64
    hi: F64

    def lower_bound(self, x: F64) -> F64:
        """(...,) a lower bound of the distance [m] from points (..., 3) to the point set.

        Inside the grid: EDT(c) − |x − c| − h·√3/2 for the voxel centre c of x (both the
        query and each point sit within half a voxel diagonal of their centres); always
        at least the distance to the points' bounding box.
        """
        h = self.voxel_m
        box = np.linalg.norm(np.maximum(np.maximum(self.lo - x, x - self.hi), 0.0), axis=-1)
        ijk = np.floor((x - self.origin) / h).astype(np.int64)
        shape = np.array(self.dist.shape)
        inside = np.all((ijk >= 0) & (ijk < shape), axis=-1)
        ijk = np.clip(ijk, 0, shape - 1)
        c = self.origin + (ijk + 0.5) * h
        edt = self.dist[ijk[..., 0], ijk[..., 1], ijk[..., 2]]
        lb = edt - np.linalg.norm(x - c, axis=-1) - SQRT3_2 * h
        return np.where(inside, np.maximum(lb, box), box)

    def upper_bound(self, x: F64) -> F64:
        """(...,) an upper bound of the distance [m] from points (..., 3) to the point set
        (inf outside the grid)."""
        h = self.voxel_m
        ijk = np.floor((x - self.origin) / h).astype(np.int64)
        shape = np.array(self.dist.shape)
        inside = np.all((ijk >= 0) & (ijk < shape), axis=-1)
        ijk = np.clip(ijk, 0, shape - 1)
        c = self.origin + (ijk + 0.5) * h
        edt = self.dist[ijk[..., 0], ijk[..., 1], ijk[..., 2]]
        ub = edt + np.linalg.norm(x - c, axis=-1) + SQRT3_2 * h
        return np.where(inside, ub, np.inf)


def build_distance_field(
    points: ArrayLike, *, voxel_m: float = 0.01, pad_m: float = 0.15
) -> DistanceField:
    """Distance field of a point set (N, 3) on a grid covering its box plus ``pad_m``."""
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if P.shape[0] == 0:
        raise PlanInputError("the environment cloud is empty", field="cloud")
    lo, hi = P.min(axis=0), P.max(axis=0)
    origin = lo - pad_m
    shape = np.ceil((hi + pad_m - origin) / voxel_m).astype(int) + 1
    occ = np.zeros(tuple(shape), dtype=bool)
    ijk = np.floor((P - origin) / voxel_m).astype(np.int64)
    occ[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = True
    dist = distance_transform_edt(~occ, sampling=voxel_m).astype(np.float32)
    return DistanceField(origin, voxel_m, dist, lo, hi)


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
            half-diagonal is added to the margin there (conservative).
        patch_radius_m: Cloud points this close to the contact waypoint are ignored for
            tool bodies when a patch centre is given [m].
        reach_m: Cloud points farther than this from the base cannot be touched and are
            dropped [m].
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
        patch_radius_m: float = 0.035,
        reach_m: float = 1.75,
    ) -> None:
        if margin_m < 0 or self_margin_m < 0:
            raise PlanInputError("margins must be >= 0 m", field="margin_m")
        self.tool = tool if isinstance(tool, ToolCalibration) else load_tool_calibration(tool)
        self.robot = robot
        self.model: SphereModel = build_sphere_model(self.tool, robot)
        self.margin_m = float(margin_m)
        self.self_margin_m = float(self_margin_m)
        self.patch_radius_m = float(patch_radius_m)
        P = np.asarray(env_points, dtype=np.float64).reshape(-1, 3)
        P = P[np.linalg.norm(P, axis=1) < reach_m]
        if P.shape[0] == 0:
            P = np.array([[1e3, 1e3, 1e3]])  # nothing within reach: a far sentinel
        pad = float(self.model.bound_radius.max()) + margin_m + 2 * voxel_m
        self.field = build_distance_field(P, voxel_m=voxel_m, pad_m=pad)
        ijk = np.floor(P / exact_voxel_m).astype(np.int64)
        base = ijk.min(axis=0)
        ijk -= base
        dims = ijk.max(axis=0) + 1
        flat = np.unique((ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2])
        cells = np.stack(np.unravel_index(flat, tuple(dims)), axis=1) + base
        self.exact_points = (cells + 0.5) * exact_voxel_m
        self.exact_slack = SQRT3_2 * exact_voxel_m
        self._tree = cKDTree(self.exact_points)
        self._fcl: Any = None
        m = self.model
        # The base link never moves: whatever it stands on (floor, pedestal) it touches in
        # every configuration, so it takes part in self-collision only.
        self._arm_prims = np.array([not p.is_tool and p.frame != 0 for p in m.primitives])
        self._env_prims = np.array([p.frame != 0 for p in m.primitives])
        prims_ = m.primitives
        self._prim_spheres = [np.nonzero(m.prim == k)[0] for k in range(len(prims_))]
        self._tool_prims = np.array([p.is_tool for p in prims_])
        self._prim_geom = {
            "frame": np.array([p.frame for p in prims_]),
            "T": np.stack([p.T_frame_prim for p in prims_]),
            "capsule": np.array([p.kind == "capsule" for p in prims_]),
            "half_length": np.array([p.half_length for p in prims_]),
            "radius": np.array([p.radius for p in prims_]),
            "half_extents": np.stack([p.half_extents for p in prims_]),
        }
        self.stats = {"configs": 0, "stage2": 0, "stage3_spheres": 0, "self_exact": 0}

    @property
    def body_names(self) -> tuple[str, ...]:
        return self.model.names

    # -- environment ------------------------------------------------------------------
    def _env(
        self, T: F64, prim_mask: NDArray[np.bool_], patch: F64 | None
    ) -> tuple[NDArray[np.bool_], NDArray[np.int64]]:
        m = self.model
        n = T.shape[0]
        prims = np.nonzero(prim_mask)[0]
        pf = np.array([m.primitives[k].frame for k in prims])
        bc = transform_local(T, pf, m.bound_center[prims])  # (n, P, 3)
        thr = m.bound_radius[prims] + self.margin_m
        doubt = self.field.lower_bound(bc) <= thr
        use_patch = patch is not None and self.patch_radius_m > 0
        collides = np.zeros(n, dtype=bool)
        body = np.full(n, -1, dtype=np.int64)
        if not doubt.any():
            return collides, body
        # stage 2: the cover spheres of primitives in doubt
        sph = np.nonzero(np.isin(m.prim, prims[doubt.any(axis=0)]))[0]
        owner_col = np.searchsorted(prims, m.prim[sph])
        cs = transform_local(T, m.frame[sph], m.center_local[sph])  # (n, S, 3)
        sel = doubt[:, owner_col]
        ci, si = np.nonzero(sel)
        self.stats["stage2"] += int(np.unique(ci).size)
        c = cs[ci, si]
        r = m.radius[sph[si]]
        lb = self.field.lower_bound(c)
        # Spheres the field clears are free even counting the patch; those it cannot
        # clear go to the exact stage, which leaves the patch out.
        flag = lb <= r + self.margin_m
        owner_all = m.prim[sph[si]]
        # A cloud point inside the ball the primitive contains about the centre is a
        # certain collision (not for tool bodies when a contact patch is left out).
        sure = flag & (self.field.upper_bound(c) <= m.inner_radius[sph[si]] + self.margin_m)
        if use_patch:
            sure &= ~self._tool_prims[owner_all]
        collides[ci[sure]] = True
        body[ci[sure]] = owner_all[sure]
        flag &= ~collides[ci]
        ci, si, c, r, lb = ci[flag], si[flag], c[flag], r[flag], lb[flag]
        if ci.size == 0:
            return collides, body
        # stage 3: exact distances from nearby cloud points to the primitive itself, the
        # most doubtful sphere of every configuration first so that most collisions
        # are settled before the rest of their spheres are looked at.
        order = np.lexsort((lb, ci))
        ci, si, c, r = ci[order], si[order], c[order], r[order]
        first = np.r_[0, np.nonzero(np.diff(ci))[0] + 1]
        rank = np.arange(ci.size) - np.repeat(first, np.diff(np.r_[first, ci.size]))
        for k in range(int(rank.max()) + 1):
            sel = (rank == k) & ~collides[ci]
            if not sel.any():
                continue
            self._exact(T, ci[sel], sph[si[sel]], c[sel], r[sel], patch, collides, body)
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
        self.stats["stage3_spheres"] += int(ci.size)
        reach = r + self.margin_m + self.exact_slack
        nbrs = self._tree.query_ball_point(c, reach)
        lens = np.fromiter((len(x) for x in nbrs), dtype=np.int64, count=len(nbrs))
        if lens.sum() == 0:
            return
        flat = np.fromiter(
            itertools.chain.from_iterable(nbrs), dtype=np.int64, count=int(lens.sum())
        )
        pair = np.repeat(np.arange(ci.size), lens)
        owner = m.prim[spheres]
        d = self._prim_distance(T, ci, owner, pair, self.exact_points[flat])
        if patch is not None and self.patch_radius_m > 0:
            tool = self._tool_prims[owner[pair]]
            in_patch = (
                np.linalg.norm(self.exact_points[flat] - patch[ci[pair]], axis=1)
                <= self.patch_radius_m
            )
            d[tool & in_patch] = np.inf
        hit = d <= self.margin_m + self.exact_slack
        hp = pair[hit]
        collides[ci[hp]] = True
        body[ci[hp]] = owner[hp]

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
        Tp = T[ci, g["frame"][owner]] @ g["T"][owner]  # (pairs, 4, 4)
        R, t = Tp[pair, :3, :3], Tp[pair, :3, 3]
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
    def _self(self, T: F64) -> tuple[NDArray[np.bool_], NDArray[np.int64]]:
        m = self.model
        n = T.shape[0]
        pairs = m.self_pairs
        pf = self._prim_geom["frame"]
        bc = transform_local(T, pf, m.bound_center)  # (n, P, 3)
        d = np.linalg.norm(bc[:, pairs[:, 0]] - bc[:, pairs[:, 1]], axis=-1)
        near = d <= m.bound_radius[pairs[:, 0]] + m.bound_radius[pairs[:, 1]] + self.self_margin_m
        collides = np.zeros(n, dtype=bool)
        body = np.full(n, -1, dtype=np.int64)
        ci, pi = np.nonzero(near)
        if ci.size == 0:
            return collides, body
        g = self._prim_geom
        A, B = pairs[pi, 0], pairs[pi, 1]
        # Capsule segments in the base frame for every (config, primitive) in play.
        Ta = T[ci, pf[A]] @ g["T"][A]
        Tb = T[ci, pf[B]] @ g["T"][B]
        ha, hb = g["half_length"][A], g["half_length"][B]
        a0 = Ta[:, :3, 3] - Ta[:, :3, 2] * ha[:, None]
        a1 = Ta[:, :3, 3] + Ta[:, :3, 2] * ha[:, None]
        both_caps = g["capsule"][A] & g["capsule"][B]
        # capsule–capsule: exact segment distance
        cc = np.nonzero(both_caps)[0]
        if cc.size:
            b0 = Tb[cc, :3, 3] - Tb[cc, :3, 2] * hb[cc, None]
            b1 = Tb[cc, :3, 3] + Tb[cc, :3, 2] * hb[cc, None]
            dd = segment_distance(a0[cc], a1[cc], b0, b1) - g["radius"][A[cc]] - g["radius"][B[cc]]
            hit = cc[dd <= self.self_margin_m]
            collides[ci[hit]] = True
            body[ci[hit]] = A[hit]
        # capsule–box: the box's cover spheres against the capsule's segment, FCL to confirm
        cb = np.nonzero(~both_caps & g["capsule"][A])[0]
        if cb.size:
            sph_of = self._prim_spheres
            cnt = np.array([sph_of[k].size for k in B[cb]])
            rep = np.repeat(cb, cnt)
            sidx = np.concatenate([sph_of[k] for k in B[cb]])
            Tf = T[ci[rep], pf[B[rep]]]  # cover spheres are stored in their frame
            centre = np.einsum("fij,fj->fi", Tf[:, :3, :3], m.center_local[sidx]) + Tf[:, :3, 3]
            dd = (
                point_segment_distance(centre, a0[rep], a1[rep])
                - g["radius"][A[rep]]
                - m.radius[sidx]
            )
            doubt = np.zeros(ci.size, dtype=bool)
            doubt[rep[dd <= self.self_margin_m]] = True
            for q in np.nonzero(doubt)[0]:
                i = int(ci[q])
                if collides[i]:
                    continue
                self.stats["self_exact"] += 1
                if self._fcl_distance(T[i], int(A[q]), int(B[q])) <= self.self_margin_m:
                    collides[i] = True
                    body[i] = int(A[q])
        return collides, body

    def _fcl_distance(self, T: F64, a: int, b: int) -> float:
        import fcl

        if self._fcl is None:
            self._fcl = [fcl_geometry(p) for p in self.model.primitives]
        objs = []
        for k in (a, b):
            p = self.model.primitives[k]
            Tk = T[p.frame] @ p.T_frame_prim
            objs.append(fcl.CollisionObject(self._fcl[k], fcl.Transform(Tk[:3, :3], Tk[:3, 3])))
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
        for s in range(0, n, chunk):
            T = frame_poses(Q[s : s + chunk], self.robot)
            pc = None if patch is None else patch[s : s + chunk]
            c, b = self._env(T, mask, pc)
            if self_check:
                sc, sb = self._self(T)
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
        T = np.broadcast_to(np.eye(4), (Tf.shape[0], 8, 4, 4)).copy()
        T[:, FLANGE] = Tf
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


def point_segment_distance(p: F64, a: F64, b: F64) -> F64:
    """Distances (N,) from points p (N, 3) to segments a–b (N, 3)."""
    ab = b - a
    t = np.clip(
        np.einsum("ni,ni->n", p - a, ab) / np.maximum(np.einsum("ni,ni->n", ab, ab), 1e-18), 0, 1
    )
    return np.asarray(np.linalg.norm(p - (a + t[:, None] * ab), axis=1))


def segment_distance(p0: F64, p1: F64, q0: F64, q1: F64) -> F64:
    """Smallest distances (N,) between segments p0–p1 and q0–q1 (each (N, 3)).

    Closest points of the two lines clamped to the segments (Ericson, Real-Time
    Collision Detection, 5.1.9), vectorised.
    """
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a = np.einsum("ni,ni->n", d1, d1)
    e = np.einsum("ni,ni->n", d2, d2)
    f = np.einsum("ni,ni->n", d2, r)
    c = np.einsum("ni,ni->n", d1, r)
    b = np.einsum("ni,ni->n", d1, d2)
    eps = 1e-18
    denom = a * e - b * b
    s = np.where(denom > eps, np.clip((b * f - c * e) / np.maximum(denom, eps), 0, 1), 0.0)
    t = np.where(e > eps, (b * s + f) / np.maximum(e, eps), 0.0)
    # t outside [0, 1]: clamp it and recompute s
    t_c = np.clip(t, 0, 1)
    s = np.where(
        t != t_c, np.where(a > eps, np.clip((t_c * b - c) / np.maximum(a, eps), 0, 1), 0.0), s
    )
    t = t_c
    return np.asarray(np.linalg.norm((p0 + s[:, None] * d1) - (q0 + t[:, None] * d2), axis=1))
