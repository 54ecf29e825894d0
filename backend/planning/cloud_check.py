"""Robot + tool bodies against the environment: the cloud and the unseen-space policy.

Owns :class:`CloudCheck`, the environment half of
:class:`~backend.planning.collision.CollisionChecker` (see that module for the stages).
Every array is in the base frame [m]; frame poses ``T`` are (8, N, 3, 4) for N
configurations (link frames 0–6, flange 7), bodies are the sphere model's P primitives,
and a *sphere* is one of the model's cover spheres.
"""

from __future__ import annotations

import itertools
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from backend.core.arrays import F64, I64, Bool

from .distance_field import WORKERS, DistanceField
from .exact_cloud import ExactCloud
from .geometry import FLANGE, ball_outside_ball, points_in_frame
from .primitive_table import PrimitiveTable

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


class CloudCheck:
    """Bodies against the cloud and the space the unseen-space policy holds occupied.

    Args:
        table: The sphere model's primitives.
        cloud: The cloud within reach, voxelised for the exact stages.
        field: Distance field of ``cloud.centres`` (None in image mode).
        free_space: The unseen-space policy, or None.
        image_mode: ``free_space`` has the capture's depth image and its ``clear`` test
            bounds the distance to the cloud too.
        margin_m: Safety margin to the cloud [m].
        carve_margin_m: Safety margin to the policy's occupied space [m].
        patch_radius_m: Tool bodies ignore the cloud this close to the contact point [m].
        tool_axis: (3,) the tool's z axis in the flange frame.
        stats: Counters shared with the checker (``stage2``, ``stage3_spheres``,
            ``stage3_exact_spheres``, ``carved``).
    """

    def __init__(
        self,
        *,
        table: PrimitiveTable,
        cloud: ExactCloud,
        field: DistanceField | None,
        free_space: Occupancy | None,
        image_mode: bool,
        margin_m: float,
        carve_margin_m: float,
        patch_radius_m: float,
        tool_axis: F64,
        stats: dict[str, int],
    ) -> None:
        self.table = table
        self.cloud = cloud
        self.field = field
        self.free_space = free_space
        self.image_mode = image_mode
        self.margin_m = margin_m
        self.carve_margin_m = carve_margin_m
        self.patch_radius_m = patch_radius_m
        self.tool_axis = tool_axis
        self.stats = stats
        # bodies the unseen-space policy does not test (the robot's own zone)
        exempt = int(getattr(free_space, "exempt_frames", -1))
        self.carve_prims: Bool = table.frame > exempt

    def clear(self, x: F64, r: F64) -> Bool:
        """(...,) True where balls (centres (..., 3), radii (...,)) are certainly farther
        than the margin from the cloud and clear of space the policy holds occupied.

        With the capture's depth image (``image_mode``) one image test of the ball
        grown by the margin settles both: in front of every depth of its footprint it
        holds no cloud point. Otherwise the cloud's distance field, then the policy.
        """
        fs = self.free_space
        if self.image_mode:
            return np.asarray(fs.clear(x, r, self.margin_m))  # type: ignore[union-attr]
        assert self.field is not None
        lower, _ = self.field.bounds(x)
        ok = np.asarray(lower > r + self.margin_m + self.cloud.slack)
        if fs is not None and ok.any():
            flat = ok.reshape(-1)  # a view: writes reach ok
            i = np.nonzero(flat)[0]
            xs = np.asarray(x).reshape(-1, 3)[i]
            flat[i] = ~fs.hits(xs, np.asarray(r).reshape(-1)[i] + self.carve_margin_m)
        return ok

    def check(
        self,
        T: F64,
        prim_mask: Bool,
        patch: F64 | None,
        bound_centres: F64 | None = None,
    ) -> tuple[Bool, I64]:
        """Bodies ``prim_mask`` against the cloud and the unseen-space policy; tool bodies
        also against the points of the contact patch off its surface
        (:meth:`_patch_intruders`).

        Args:
            T: (8, N, 3, 4) frame poses.
            prim_mask: (P,) bodies to test.
            patch: (N, 3) contact points (tool bodies ignore the cloud near them) or None.
            bound_centres: (N, P, 3) bounding-sphere centres of all bodies, if known.

        Returns:
            ``(collides (N,), body (N,))``, body −1 where free.
        """
        prims = np.nonzero(prim_mask)[0]
        centres = (
            bound_centres[:, prims]
            if bound_centres is not None
            else self.table.bound_centres(T, prims)
        )
        collides, body = self._spheres(T, prims, centres, patch)
        tool_mask = prim_mask & self.table.is_tool
        if patch is not None and self.patch_radius_m > 0 and tool_mask.any():
            self._patch_intruders(T, tool_mask, patch, collides, body)
        return collides, body

    def _ball_query(self, centres: F64, radii: F64 | float) -> tuple[I64, I64]:
        """The cloud's voxels within ``radii`` of each of K ``centres`` (K, 3): their
        count per centre (K,) and their indices, concatenated in centre order."""
        found = self.cloud.tree.query_ball_point(centres, radii, workers=WORKERS)
        counts = np.fromiter((len(x) for x in found), dtype=np.int64, count=len(found))
        total = int(counts.sum())
        voxels = np.fromiter(itertools.chain.from_iterable(found), dtype=np.int64, count=total)
        return counts, voxels

    def _patch_intruders(
        self, T: F64, tool_mask: Bool, patch: F64, collides: Bool, body: I64
    ) -> None:
        """Tool bodies against the cloud's points inside the contact patch that are not
        on the contacted surface: farther than ``PATCH_SLAB_M`` from the plane through
        the patch centre normal to the tool's axis (a table seen through a hole next to
        the contact point, a step, the floor). Sets ``collides``/``body`` (N,) in place.

        The cloud is taken as the means of its points per exact voxel (3 mm) here: the
        camera's noise on a glossy surface (σ up to ~5 mm) would otherwise put single
        points of the contacted surface off it; the mean of a voxel of a surface lies
        on it to σ/√n.
        """
        live = np.nonzero(~collides)[0]
        if live.size == 0:
            return
        radius = self.patch_radius_m
        centre = patch[live]  # (L, 3)
        axis = T[FLANGE][live, :, :3] @ self.tool_axis  # (L, 3) tool axes
        counts, voxels = self._ball_query(centre, radius + self.cloud.slack)
        if voxels.size == 0:
            return
        row = np.repeat(np.arange(live.size), counts)
        mean = self.cloud.voxel_mean[voxels]
        offset = mean - centre[row]
        keep = (np.einsum("ij,ij->i", offset, offset) <= radius * radius) & (
            np.abs(np.einsum("ij,ij->i", offset, axis[row])) > PATCH_SLAB_M
        )
        if not keep.any():
            return
        row, mean = row[keep], mean[keep]
        for k in np.nonzero(tool_mask)[0]:
            owner = np.full(live.size, k)
            poses = self.table.poses(T, live, owner)
            near = self.table.distances(poses, owner, row, mean) <= self.margin_m
            hit = np.unique(row[near])
            hit = hit[~collides[live[hit]]]
            collides[live[hit]] = True
            body[live[hit]] = k

    def _spheres(
        self, T: F64, prims: I64, bound_centres: F64, patch: F64 | None
    ) -> tuple[Bool, I64]:
        """Stages 1–3 for bodies ``prims`` (B,) with bounding-sphere centres (N, B, 3).

        1. each body's bounding sphere (:meth:`clear`); a clear one needs nothing more;
        2. the cover spheres of every (configuration, body) in doubt
           (:meth:`_cover_spheres`);
        3. the nearest cloud voxel of every sphere still in doubt, then exact distances
           to the body (:meth:`_exact`).

        Returns:
            ``(collides (N,), body (N,))``, body −1 where free.
        """
        model = self.table.model
        n_configs = T.shape[1]
        collides = np.zeros(n_configs, dtype=bool)
        body = np.full(n_configs, -1, dtype=np.int64)
        # stage 1: each body's bounding sphere; a clear one needs nothing more
        radii = np.broadcast_to(model.bound_radius[prims], bound_centres.shape[:2])
        doubt = ~self.clear(bound_centres, radii)
        if not doubt.any():
            return collides, body
        self.stats["stage2"] += int(doubt.any(axis=1).sum())
        open_ = self._cover_spheres(T, prims, doubt, patch, collides, body)
        if open_ is None:
            return collides, body
        config, sphere, centre, reach_centre, reach_radius, patched = open_
        # stage 3a: the nearest cloud voxel of every sphere in doubt at once (for tool
        # spheres next to the contact patch: of the part of their reach outside it)
        self.stats["stage3_spheres"] += int(config.size)
        nearest, _ = self.cloud.tree.query(
            reach_centre, k=1, distance_upper_bound=float(reach_radius.max()), workers=WORKERS
        )
        owner = model.prim[sphere]
        in_reach = nearest <= reach_radius
        sure = (
            in_reach
            & ~patched
            & (nearest + self.cloud.slack <= model.inner_radius[sphere] + self.margin_m)
        )
        collides[config[sure]] = True
        body[config[sure]] = owner[sure]
        sel = in_reach & ~sure & ~collides[config]
        if not sel.any():
            return collides, body
        lower = nearest[sel] - reach_radius[sel]
        config, sphere, centre = config[sel], sphere[sel], centre[sel]
        radius = model.radius[sphere]
        # stage 3b: exact distances from the cloud's points near them to the body itself,
        # the sphere nearest the cloud of every configuration first so that most
        # collisions are settled before the rest of their spheres are looked at
        order = np.lexsort((lower, config))
        config, sphere, centre, radius = config[order], sphere[order], centre[order], radius[order]
        first = np.r_[0, np.nonzero(np.diff(config))[0] + 1]
        rank = np.arange(config.size) - np.repeat(first, np.diff(np.r_[first, config.size]))
        for k in range(int(rank.max()) + 1):
            now = (rank == k) & ~collides[config]
            if now.any():
                self._exact(
                    T, config[now], sphere[now], centre[now], radius[now], patch, collides, body
                )
        return collides, body

    def _cover_spheres(
        self,
        T: F64,
        prims: I64,
        doubt: Bool,
        patch: F64 | None,
        collides: Bool,
        body: I64,
    ) -> tuple[I64, I64, F64, F64, F64, Bool] | None:
        """Stage 2: the cover spheres of the (configuration, body) pairs in ``doubt``
        (N, B) against the distance field and the policy.

        A cover sphere that reaches space the policy holds occupied is a collision (set
        in ``collides``/``body`` (N,) in place). For tool bodies with a contact patch only
        the part of each sphere's reach (radius + margin) outside the patch counts.

        Returns:
            The S spheres still in doubt in configurations not yet colliding, or None:
            ``(config (S,), sphere (S,), centre (S, 3), reach_centre (S, 3),
            reach_radius (S,), patched (S,))``, the reach being the ball (grown by the
            margin and the voxel slack, cut by the patch) that must hold no cloud voxel.
        """
        model, table = self.table.model, self.table
        fs = self.free_space
        use_patch = patch is not None and self.patch_radius_m > 0
        pad = self.margin_m + self.cloud.slack
        found: list[tuple[I64, I64, F64, F64, F64, Bool]] = []
        for col in np.nonzero(doubt.any(axis=0))[0]:
            k = int(prims[col])
            rows = np.nonzero(doubt[:, col] & ~collides)[0]
            if rows.size == 0:
                continue
            patched = use_patch and bool(table.is_tool[k])
            spheres = table.patch_spheres[k] if patched else table.spheres[k]
            centres = points_in_frame(T[table.frame[k]][rows], model.center_local[spheres])
            shape = centres.shape[:2]  # (rows, spheres)
            centre = centres.reshape(-1, 3)
            radius = np.tile(model.radius[spheres], rows.size)
            carve_empty: Bool | None = None
            if patched:
                assert patch is not None
                contact = np.repeat(patch[rows], spheres.size, axis=0)
                # what each sphere reaches outside the contact patch, margin included
                reach_centre, reach_radius, empty = ball_outside_ball(
                    centre, radius + pad, contact, self.patch_radius_m
                )
                open_ = ~empty
                i = np.nonzero(open_)[0]
                open_[i] = ~self.clear(reach_centre[i], np.maximum(reach_radius[i] - pad, 0.0))
                carve_centre, carve_radius, carve_empty = ball_outside_ball(
                    centre, radius + self.carve_margin_m, contact, self.patch_radius_m
                )
            else:
                reach_centre, reach_radius = centre, radius + pad
                open_ = ~self.clear(centre, radius)
                carve_centre, carve_radius = centre, radius + self.carve_margin_m
            if fs is not None and self.carve_prims[k] and open_.any():
                # a cover sphere reaching space the policy holds occupied: a collision
                i = np.nonzero(open_)[0]
                if carve_empty is not None:
                    i = i[~carve_empty[i]]
                hit = np.zeros(centre.shape[0], dtype=bool)
                hit[i] = fs.hits(carve_centre[i], carve_radius[i])
                hit_row = hit.reshape(shape).any(axis=1)
                collides[rows[hit_row]] = True
                body[rows[hit_row]] = k
                self.stats["carved"] += int(hit_row.sum())
                open_ &= ~np.repeat(hit_row, spheres.size)
            still = np.nonzero(open_)[0]
            if still.size:
                found.append(
                    (
                        rows[still // spheres.size],
                        spheres[still % spheres.size],
                        centre[still],
                        reach_centre[still],
                        reach_radius[still],
                        np.full(still.size, patched),
                    )
                )
        if not found:
            return None
        columns = tuple(np.concatenate(x) for x in zip(*found, strict=True))
        keep = ~collides[columns[0]]
        config, sphere, centre, reach_centre, reach_radius, patched = (x[keep] for x in columns)
        if config.size == 0:
            return None
        return config, sphere, centre, reach_centre, reach_radius, patched

    def _exact(
        self,
        T: F64,
        config: I64,
        sphere: I64,
        centre: F64,
        radius: F64,
        patch: F64 | None,
        collides: Bool,
        body: I64,
    ) -> None:
        """Stage 3b for S spheres: exact distances from every cloud point of the voxels
        within reach of each sphere (radius + margin + voxel slack) to the sphere's body;
        marks ``collides``/``body`` (N,) in place.

        Args:
            T: (8, N, 3, 4) frame poses.
            config: (S,) configuration of each sphere.
            sphere: (S,) sphere index in the model.
            centre: (S, 3) sphere centres [m].
            radius: (S,) sphere radii [m].
            patch: (N, 3) contact points (tool bodies ignore the cloud near them) or None.
            collides: (N,) collision flags, updated.
            body: (N,) colliding body, updated.
        """
        cloud = self.cloud
        self.stats["stage3_exact_spheres"] += int(config.size)
        counts, voxels = self._ball_query(centre, radius + self.margin_m + cloud.slack)
        if voxels.size == 0:
            return
        # every cloud point of the voxels found (the voxel centres' slack is gone here),
        # in chunks of whole spheres of at most EXACT_CHUNK point pairs
        start = cloud.voxel_start
        points_per_voxel = start[voxels + 1] - start[voxels]
        sphere_of = np.repeat(np.arange(config.size), counts)
        per_sphere = np.bincount(sphere_of, weights=points_per_voxel, minlength=config.size).astype(
            np.int64
        )
        voxel_end = np.cumsum(counts)
        pair_end = np.cumsum(per_sphere)
        owner = self.table.model.prim[sphere]
        poses = self.table.poses(T, config, owner)
        a = 0
        while a < config.size:
            b = int(np.searchsorted(pair_end, pair_end[a] - per_sphere[a] + EXACT_CHUNK, "right"))
            b = max(b, a + 1)
            live = ~collides[config[a:b]]
            if live.any():
                v0 = int(voxel_end[a] - counts[a])
                chunk_voxels = voxels[v0 : voxel_end[b - 1]]
                chunk_counts = points_per_voxel[v0 : voxel_end[b - 1]]
                keep = np.repeat(live, counts[a:b])
                chunk_voxels, chunk_counts = chunk_voxels[keep], chunk_counts[keep]
                live_spheres = np.nonzero(live)[0] + a
                pair = np.repeat(np.repeat(live_spheres, counts[live_spheres]), chunk_counts)
                first = np.repeat(start[chunk_voxels], chunk_counts)
                idx = (
                    first
                    + np.arange(first.size)
                    - np.repeat(np.cumsum(chunk_counts) - chunk_counts, chunk_counts)
                )
                pts = cloud.points[idx]
                dist = self.table.distances(poses, owner, pair, pts)
                if patch is not None and self.patch_radius_m > 0:
                    tool = self.table.is_tool[owner[pair]]
                    near = np.linalg.norm(pts - patch[config[pair]], axis=1) <= self.patch_radius_m
                    dist[tool & near] = np.inf
                hit = pair[dist <= self.margin_m]
                collides[config[hit]] = True
                body[config[hit]] = owner[hit]
            a = b
