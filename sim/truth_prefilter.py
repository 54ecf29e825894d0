"""The exact checker's conservative pre-filter: robot bodies as spheres against the scene.

Every robot body that takes part in the environment test stands for the pre-filter as
spheres (:class:`Pieces`): a capsule as its cover spheres
(:func:`backend.planning.geometry.build_sphere_model`), a box as its bounding sphere;
with a contact patch a tool box's fine cover (if it has one) stands for it against the
part. :meth:`Prefilter.bounds` turns the scene's lower bounds of ball distances
(:meth:`sim.truth_scene.TrueScene.lower`) into lower and upper bounds of every body's
distance to every scene body; what they settle needs no exact distance.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from backend.core.arrays import F64
from backend.planning import SphereModel, ball_outside_ball, transform_local

from .truth_scene import TrueScene


class Pieces(NamedTuple):
    """Spheres of the pre-filter, grouped by body.

    Attributes:
        frame: (S,) frame index of each sphere.
        local: (S, 3) centre in its frame [m].
        radius: (S,) radius [m].
        inner: (S,) radius of the ball about the centre inside the body [m].
        col: (S,) index into the environment bodies, non-decreasing.
        start: (E,) first sphere of each environment body.
    """

    frame: NDArray[np.int64]
    local: F64
    radius: F64
    inner: F64
    col: NDArray[np.int64]
    start: NDArray[np.int64]


def body_pieces(model: SphereModel, env_bodies: NDArray[np.int64], *, patched: bool) -> Pieces:
    """The pre-filter's spheres of the bodies ``env_bodies`` (E,), in their order.

    Args:
        model: The robot + tool sphere model.
        env_bodies: Indices of the bodies tested against the scene.
        patched: With a contact patch (a tool box's fine cover stands for it).
    """
    m = model
    frame, local, radius, inner, col = [], [], [], [], []
    for c, k in enumerate(env_bodies):
        p = m.primitives[k]
        fine = np.nonzero((m.prim == k) & m.contact)[0]
        if p.kind == "capsule" or (patched and p.is_tool and fine.size):
            s = np.nonzero((m.prim == k) & ~m.contact)[0] if p.kind == "capsule" else fine
            frame.append(m.frame[s])
            local.append(m.center_local[s])
            radius.append(m.radius[s])
            inner.append(m.inner_radius[s])
            col.append(np.full(s.size, c))
        else:
            frame.append(np.array([p.frame]))
            local.append(m.bound_center[k][None])
            radius.append(np.array([m.bound_radius[k]]))
            inner.append(np.array([float(np.min(p.half_extents))]))  # a box's inner ball
            col.append(np.array([c]))
    cols = np.concatenate(col)
    return Pieces(
        np.concatenate(frame),
        np.concatenate(local),
        np.concatenate(radius),
        np.concatenate(inner),
        cols,
        np.r_[0, np.nonzero(np.diff(cols))[0] + 1],
    )


class Prefilter:
    """Bounds of robot bodies' distances to a true scene (see the module).

    Args:
        model: The robot + tool sphere model.
        scene: The station's true scene.
        env_bodies: (E,) indices of the bodies tested against the scene.
    """

    def __init__(self, model: SphereModel, scene: TrueScene, env_bodies: NDArray[np.int64]) -> None:
        self.scene = scene
        self._env_bodies = env_bodies
        self._tool = np.array([p.is_tool for p in model.primitives])[env_bodies]
        self._pieces = body_pieces(model, env_bodies, patched=False)
        self._patch_pieces = body_pieces(model, env_bodies, patched=True)

    def bounds(
        self, F: F64, pc: F64 | None, rho: float, limit: float, thresholds: tuple[float, ...]
    ) -> tuple[F64, F64]:
        """Bounds of every environment body's distance to every scene body.

        Args:
            F: (N, 8, 4, 4) frame poses.
            pc: (N, 3) contact patch centres or None.
            rho: Patch radius [m].
            limit: The bounds are tight up to this distance [m].
            thresholds: Distances [m] at which the tool's bounds against the part outside
                the patch are tested (the bound is the largest one passed).

        Returns:
            ``(lower (N, E, O), upper (N, E))``: lower bounds per scene body, and an upper
            bound of the body's distance to the scene (∞ where none is known), both [m].
        """
        scene = self.scene
        n = F.shape[0]
        n_body, n_obj = self._env_bodies.size, len(scene.bodies)
        lb = np.empty((n, n_body, n_obj))
        ub = np.full((n, n_body), np.inf)
        for j, ob in enumerate(scene.bodies):
            pieces = self._patch_pieces if ob.is_part and pc is not None else self._pieces
            X = transform_local(F, pieces.frame, pieces.local)
            x = X.reshape(-1, 3)
            r = np.tile(pieces.radius, n)
            if ob.is_part and pc is not None:
                tool = np.tile(self._tool[pieces.col], n)
                w = np.repeat(pc, pieces.radius.size, axis=0)
                low = scene.lower(ob, x, r, limit)  # the whole part: a bound for all
                # a tool piece is farther than t from the part outside the patch ball if
                # its ball grown by t holds no part surface outside the patch ball
                xt, rt, wt = x[tool], r[tool], w[tool]
                lt = low[tool]
                for t in thresholds:
                    cc, rr, empty = ball_outside_ball(xt, rt + t, wt, rho)
                    clear = empty | (scene.lower(ob, cc, rr, 0.0) > 0)
                    lt = np.where(clear, np.maximum(lt, t + 1e-9), lt)
                low[tool] = lt
            else:
                tool = np.zeros(x.shape[0], dtype=bool)
                low = scene.lower(ob, x, r, limit)
            lb[:, :, j] = np.minimum.reduceat(low.reshape(n, -1), pieces.start, axis=1)
            if ob.tree is not None:
                # the nearest sample (a surface point) from a piece's centre minus the ball
                # about it inside the body
                bound = min(limit, scene.query_m) + float(pieces.radius.max())
                d, _ = ob.tree.query(x, k=1, distance_upper_bound=bound)
                u = d - np.tile(pieces.inner, n)
                u[tool] = np.inf
                ub = np.minimum(ub, np.minimum.reduceat(u.reshape(n, -1), pieces.start, axis=1))
        return lb, ub


__all__ = ["Pieces", "Prefilter", "body_pieces"]
