"""Self-collision of robot + tool: the sphere model's body pairs, batched.

Owns :class:`SelfCollision`. The pairs are those of
:attr:`~backend.planning.geometry.SphereModel.self_pairs` (bodies at least three links
apart); capsule–capsule pairs are settled by their bounding spheres, then the exact
segment distance; capsule–box pairs (arm capsules against tool boxes) by the tool's
bounding sphere, each box's bounding sphere and its cover spheres against the capsule's
segment, and python-fcl for the few still in doubt.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from backend.core.arrays import F64, I64

from .errors import PlanInputError
from .fcl_model import fcl_geometry
from .geometry import FLANGE, point_segment_distance, points_in_frame, segment_distance
from .primitive_table import PrimitiveTable


class SelfCollision:
    """The self-collision test of one sphere model.

    Args:
        table: The model's primitives as arrays.

    Raises:
        PlanInputError: when a box of a self-collision pair is not a tool body.
    """

    def __init__(self, table: PrimitiveTable) -> None:
        model = table.model
        self.table = table
        pairs = model.self_pairs
        both_caps = table.capsule[pairs[:, 0]] & table.capsule[pairs[:, 1]]
        self.capsule_pairs: I64 = pairs[both_caps]
        cap_box = pairs[~both_caps]
        # capsule first, box second
        swap = ~table.capsule[cap_box[:, 0]]
        cap_box[swap] = cap_box[swap][:, ::-1]
        if not np.all(table.frame[cap_box[:, 1]] == FLANGE):
            raise PlanInputError("self-collision boxes must be tool bodies", field="tool")
        self.box_caps: I64 = np.unique(cap_box[:, 0])
        """(K,) the capsules paired with a tool box."""
        self.boxes_of: dict[int, I64] = {
            int(c): cap_box[cap_box[:, 0] == c, 1] for c in self.box_caps
        }
        """Per capsule of ``box_caps``, the tool boxes it is paired with."""
        tool_ids = np.nonzero(table.is_tool)[0]
        centre = model.bound_center[tool_ids].mean(axis=0) if tool_ids.size else np.zeros(3)
        self.tool_center: F64 = centre
        """(3,) centre of the tool's bounding sphere in the flange frame [m]."""
        self.tool_radius = (
            float(
                np.max(
                    np.linalg.norm(model.bound_center[tool_ids] - centre, axis=1)
                    + model.bound_radius[tool_ids]
                )
            )
            if tool_ids.size
            else 0.0
        )
        """Radius of the tool's bounding sphere [m]."""
        self._fcl: list[Any] | None = None

    def check(
        self, T: F64, bound_centres: F64, margin_m: float, stats: dict[str, int]
    ) -> tuple[NDArray[np.bool_], I64]:
        """Configurations whose bodies come within ``margin_m`` of each other.

        Args:
            T: (8, N, 3, 4) frame poses in the base frame [m].
            bound_centres: (N, P, 3) bounding-sphere centres of all P primitives
                [m, base frame].
            margin_m: Safety margin between bodies [m].
            stats: Counters; ``self_exact`` counts the exact (FCL) tests.

        Returns:
            ``(collides (N,), body (N,))``: the capsule of a colliding pair, −1 where free.
        """
        n_configs = T.shape[1]
        collides = np.zeros(n_configs, dtype=bool)
        body = np.full(n_configs, -1, dtype=np.int64)
        cap_ends = self.table.cap_ends(T)  # (N, C, 2, 3)
        self._capsule_capsule(cap_ends, bound_centres, margin_m, collides, body)
        config, cap, box = self._capsule_box_candidates(
            T, cap_ends, bound_centres, margin_m, collides
        )
        if config.size == 0:
            return collides, body
        doubt = self._sphere_doubt(T, cap_ends, config, cap, box, margin_m)
        for k in np.nonzero(doubt)[0]:
            i = int(config[k])
            if collides[i]:
                continue
            stats["self_exact"] += 1
            if self._fcl_distance(T[:, i], int(cap[k]), int(box[k])) <= margin_m:
                collides[i] = True
                body[i] = int(cap[k])
        return collides, body

    def _capsule_capsule(
        self,
        cap_ends: F64,
        bound_centres: F64,
        margin_m: float,
        collides: NDArray[np.bool_],
        body: I64,
    ) -> None:
        """Capsule pairs: bounding spheres, then the exact segment distance; marks
        ``collides``/``body`` (N,) in place."""
        model, table = self.table.model, self.table
        first, second = self.capsule_pairs[:, 0], self.capsule_pairs[:, 1]
        centre_gap = np.linalg.norm(bound_centres[:, first] - bound_centres[:, second], axis=-1)
        config, pair = np.nonzero(
            centre_gap <= model.bound_radius[first] + model.bound_radius[second] + margin_m
        )
        if not config.size:
            return
        a, b = first[pair], second[pair]
        ends_a = cap_ends[config, table.cap_col[a]]
        ends_b = cap_ends[config, table.cap_col[b]]
        axis_gap = segment_distance(ends_a[:, 0], ends_a[:, 1], ends_b[:, 0], ends_b[:, 1])
        hit = axis_gap - table.radius[a] - table.radius[b] <= margin_m
        collides[config[hit]] = True
        body[config[hit]] = a[hit]

    def _capsule_box_candidates(
        self,
        T: F64,
        cap_ends: F64,
        bound_centres: F64,
        margin_m: float,
        collides: NDArray[np.bool_],
    ) -> tuple[I64, I64, I64]:
        """Capsule–box pairs whose bounding spheres may touch, in configurations not
        yet colliding: first the tool's bounding sphere, then each box's, against the
        capsule's segment.

        Returns:
            ``(config, capsule, box)``, each (K,).
        """
        model, table = self.table.model, self.table
        n_configs = T.shape[1]
        caps = self.box_caps
        tool_centre = points_in_frame(T[FLANGE], self.tool_center[None])[:, 0]  # (N, 3)
        ends = cap_ends[:, table.cap_col[caps]]  # (N, K, 2, 3)
        n_caps = caps.size
        tool_gap = (
            point_segment_distance(
                np.repeat(tool_centre, n_caps, axis=0),
                ends[:, :, 0].reshape(-1, 3),
                ends[:, :, 1].reshape(-1, 3),
            ).reshape(n_configs, n_caps)
            - table.radius[caps]
        )
        near_tool = (tool_gap <= self.tool_radius + margin_m) & ~collides[:, None]
        configs, capsules, boxes_ = [], [], []
        for col in np.nonzero(near_tool.any(axis=0))[0]:
            cap = int(caps[col])
            rows = np.nonzero(near_tool[:, col])[0]
            boxes = self.boxes_of[cap]
            seg = cap_ends[rows, table.cap_col[cap]]  # (r, 2, 3)
            n_boxes = boxes.size
            box_gap = (
                point_segment_distance(
                    bound_centres[rows][:, boxes].reshape(-1, 3),
                    np.repeat(seg[:, 0], n_boxes, axis=0),
                    np.repeat(seg[:, 1], n_boxes, axis=0),
                ).reshape(rows.size, n_boxes)
                - table.radius[cap]
            )
            row, box = np.nonzero(box_gap <= model.bound_radius[boxes] + margin_m)
            configs.append(rows[row])
            capsules.append(np.full(row.size, cap))
            boxes_.append(boxes[box])
        if not configs:
            empty = np.zeros(0, dtype=np.int64)
            return empty, empty, empty
        return np.concatenate(configs), np.concatenate(capsules), np.concatenate(boxes_)

    def _sphere_doubt(
        self, T: F64, cap_ends: F64, config: I64, cap: I64, box: I64, margin_m: float
    ) -> NDArray[np.bool_]:
        """(K,) True where a cover sphere of the box comes within ``margin_m`` of the
        capsule (the pair needs the exact test)."""
        model, table = self.table.model, self.table
        ends = cap_ends[config, table.cap_col[cap]]
        spheres_of = table.spheres
        count = np.array([spheres_of[k].size for k in box])
        rep = np.repeat(np.arange(config.size), count)
        sphere = np.concatenate([spheres_of[k] for k in box])
        T_base_frame = T[table.frame[box[rep]], config[rep]]  # spheres are in their frame
        centre = (
            np.einsum("fij,fj->fi", T_base_frame[:, :, :3], model.center_local[sphere])
            + T_base_frame[:, :, 3]
        )
        gap = (
            point_segment_distance(centre, ends[rep, 0], ends[rep, 1])
            - table.radius[cap[rep]]
            - model.radius[sphere]
        )
        doubt = np.zeros(config.size, dtype=bool)
        doubt[rep[gap <= margin_m]] = True
        return doubt

    def _fcl_distance(self, T: F64, a: int, b: int) -> float:
        """Exact distance [m] between primitives a and b; T (8, 3, 4) the frame poses."""
        import fcl

        prims = self.table.model.primitives
        if self._fcl is None:
            self._fcl = [fcl_geometry(p) for p in prims]
        objs = []
        for k in (a, b):
            p = prims[k]
            Tk = T[p.frame][:, :3] @ p.T_frame_prim[:3, :3]
            tk = T[p.frame][:, :3] @ p.T_frame_prim[:3, 3] + T[p.frame][:, 3]
            objs.append(fcl.CollisionObject(self._fcl[k], fcl.Transform(Tk, tk)))
        res = fcl.DistanceResult()
        return float(fcl.distance(objs[0], objs[1], fcl.DistanceRequest(), res))
