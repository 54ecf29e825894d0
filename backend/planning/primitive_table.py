"""The sphere model's primitives as arrays, and their poses and distances in a batch.

Owns :class:`PrimitiveTable`: per-primitive arrays (frame, pose in the frame, kind and
size, which are tool bodies, which spheres cover each) gathered once from a
:class:`~backend.planning.geometry.SphereModel`, and the batched geometry the collision
checker's stages share: bounding-sphere centres, primitive poses, exact point-to-primitive
distances and capsule segment ends, all in the base frame.

Frame poses ``T`` are (8, N, 3, 4): the top three rows of the pose of each frame (link
frames 0–6, flange 7) in the base frame, for N configurations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from backend.core.arrays import F64, I64

from .geometry import SphereModel, points_in_frame


@dataclass(frozen=True)
class PrimitiveTable:
    """The P primitives of a sphere model as arrays.

    Attributes:
        model: The sphere model.
        frame: (P,) frame index of each primitive.
        T_frame_prim: (P, 4, 4) pose of each primitive in its frame.
        capsule: (P,) True for capsules, False for boxes.
        half_length: (P,) capsule half segment length [m] (0 for boxes).
        radius: (P,) capsule radius [m] (0 for boxes).
        half_extents: (P, 3) box half sizes [m] (zeros for capsules).
        is_tool: (P,) True for tool bodies (given in the flange frame).
        spheres: Per primitive, its cover spheres off the probe's contact face.
        patch_spheres: Per primitive, its contact-face spheres where it has any (tested
            when the contact patch is left out), else ``spheres``.
        caps: (C,) the capsules' primitive indices.
        cap_col: (P,) each primitive's position in ``caps`` (−1 for boxes).
        cap_ends_local: (C, 2, 3) each capsule's segment end points in its frame [m].
    """

    model: SphereModel
    frame: I64
    T_frame_prim: F64
    capsule: NDArray[np.bool_]
    half_length: F64
    radius: F64
    half_extents: F64
    is_tool: NDArray[np.bool_]
    spheres: list[I64]
    patch_spheres: list[I64]
    caps: I64
    cap_col: I64
    cap_ends_local: F64

    @classmethod
    def build(cls, model: SphereModel) -> PrimitiveTable:
        """Gather the arrays of a sphere model's primitives."""
        prims = model.primitives
        spheres = [np.nonzero((model.prim == k) & ~model.contact)[0] for k in range(len(prims))]
        patch_spheres = [
            np.nonzero((model.prim == k) & model.contact)[0]
            if model.contact[model.prim == k].any()
            else own
            for k, own in enumerate(spheres)
        ]
        capsule = np.array([p.kind == "capsule" for p in prims])
        caps = np.nonzero(capsule)[0]
        cap_col = np.full(len(prims), -1)
        cap_col[caps] = np.arange(caps.size)
        ends = []
        for k in caps:
            T = prims[k].T_frame_prim
            h = prims[k].half_length
            ends.append([T[:3, 3] - h * T[:3, 2], T[:3, 3] + h * T[:3, 2]])
        return cls(
            model=model,
            frame=np.array([p.frame for p in prims]),
            T_frame_prim=np.stack([p.T_frame_prim for p in prims]),
            capsule=capsule,
            half_length=np.array([p.half_length for p in prims]),
            radius=np.array([p.radius for p in prims]),
            half_extents=np.stack([p.half_extents for p in prims]),
            is_tool=np.array([p.is_tool for p in prims]),
            spheres=spheres,
            patch_spheres=patch_spheres,
            caps=caps,
            cap_col=cap_col,
            cap_ends_local=np.array(ends),
        )

    def bound_centres(self, T: F64, prims: I64) -> F64:
        """(N, len(prims), 3) bounding-sphere centres [m, base frame] of primitives
        ``prims`` at frame poses ``T`` (8, N, 3, 4)."""
        out = np.empty((T.shape[1], prims.size, 3))
        prim_frame = self.frame[prims]
        for f in np.unique(prim_frame):
            sel = prim_frame == f
            out[:, sel] = points_in_frame(T[f], self.model.bound_center[prims[sel]])
        return out

    def poses(self, T: F64, config: I64, owner: I64) -> F64:
        """(K, 3, 4) base-frame poses of primitives ``owner`` (K,) in configurations
        ``config`` (K,), from frame poses ``T`` (8, N, 3, 4)."""
        T_base_frame = T[self.frame[owner], config]  # (K, 3, 4)
        T_frame_prim = self.T_frame_prim[owner]
        out = np.empty_like(T_base_frame)
        out[:, :, :3] = np.einsum("kij,kjl->kil", T_base_frame[:, :, :3], T_frame_prim[:, :3, :3])
        out[:, :, 3] = (
            np.einsum("kij,kj->ki", T_base_frame[:, :, :3], T_frame_prim[:, :3, 3])
            + T_base_frame[:, :, 3]
        )
        return out

    def distances(self, poses: F64, owner: I64, pair: I64, points: F64) -> F64:
        """Exact distances (F,) [m] from points (F, 3) [m, base frame] to the primitive
        of their sphere ``pair`` (F,); ``poses`` (K, 3, 4) and ``owner`` (K,) are the
        primitives' base-frame poses and indices per sphere (:meth:`poses`)."""
        R, t = poses[pair, :, :3], poses[pair, :, 3]
        local = np.einsum("fji,fj->fi", R, points - t)  # in the primitive's frame
        prim = owner[pair]
        half_length = self.half_length[prim]
        z = np.clip(local[:, 2], -half_length, half_length)
        axial = local.copy()
        axial[:, 2] -= z
        d_cap = np.linalg.norm(axial, axis=1) - self.radius[prim]
        d_box = np.linalg.norm(np.maximum(np.abs(local) - self.half_extents[prim], 0.0), axis=1)
        return np.asarray(np.where(self.capsule[prim], d_cap, d_box))

    def cap_ends(self, T: F64) -> F64:
        """(N, C, 2, 3) capsule segment end points [m, base frame] at frame poses ``T``
        (8, N, 3, 4)."""
        caps = self.caps
        out = np.empty((T.shape[1], caps.size, 2, 3))
        cap_frame = self.frame[caps]
        for f in np.unique(cap_frame):
            sel = np.nonzero(cap_frame == f)[0]
            pts = points_in_frame(T[f], self.cap_ends_local[sel].reshape(-1, 3))
            out[:, sel] = pts.reshape(T.shape[1], sel.size, 2, 3)
        return out
