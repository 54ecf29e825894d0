"""Throughput of the planner's checker and the exact coal baselines of ``bench.collision``.

The baselines are coal on the cloud the checker holds, one collision object per robot
body against the environment (with the checker's margin): the cloud as a ``coal.OcTree``
and as an OBBRSS BVH of one degenerate triangle per point (see ``bench.collision``).
"""

from __future__ import annotations

import functools
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from backend.core.arrays import F64, Bool  # noqa: E402
from backend.planning import CollisionChecker  # noqa: E402
from bench.collision_stations import Configs  # noqa: E402


# -- throughput -------------------------------------------------------------------------
def best_rate(fn: Callable[[], object], n: int, repeats: int = 3) -> float:
    """n / the best of ``repeats`` wall times of fn() [1/s]."""
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return float(n / best)


def throughput(checker: CollisionChecker, contact: Configs, free: Configs) -> dict[str, float]:
    """Configurations/s of the planner's checker on contact and free-space batches."""
    out: dict[str, float] = {}
    for name, c in (("contact", contact), ("free", free)):
        if len(c) == 0:
            continue
        w = c.take(np.arange(min(1000, len(c))))
        checker.check(w.q, patch_centers=w.patch)  # warm-up
        out[name] = best_rate(functools.partial(checker.check, c.q, patch_centers=c.patch), len(c))
    return out


class CoalBaseline:
    """Robot bodies (coal) against one environment object, per configuration.

    Args:
        env: coal geometry of the cloud in the base frame.
        checker: Supplies the bodies (its sphere model's primitives) and the margin.
    """

    def __init__(self, env: Any, checker: CollisionChecker) -> None:
        import coal

        self.last_calls = 0

        prims = checker.model.primitives
        # the base link never moves and is not tested against the environment (as in the
        # planner and the truth); the tool first: near the part it is hit most often
        self.ids = sorted(
            (k for k, p in enumerate(prims) if p.frame != 0), key=lambda k: -prims[k].frame
        )
        self.frame = np.array([prims[k].frame for k in self.ids])
        self.T = np.stack([prims[k].T_frame_prim for k in self.ids])
        # coal.ComputeCollision keeps raw pointers: the geometries must outlive it
        self.env = env
        self.shapes = [
            coal.Capsule(p.radius, 2.0 * p.half_length)
            if p.kind == "capsule"
            else coal.Box(*(2.0 * p.half_extents))
            for p in (prims[k] for k in self.ids)
        ]
        self.calls = [coal.ComputeCollision(s, env) for s in self.shapes]
        self.req = coal.CollisionRequest()
        self.req.security_margin = checker.margin_m
        self.robot = checker.robot
        self._coal = coal

    def collides(self, q: F64) -> Bool:
        """(N,) True where a body is within the margin of the environment."""
        from backend.planning import frames_fast

        coal = self._coal
        F = frames_fast(q, self.robot)[self.frame]  # (B, N, 3, 4)
        R = np.einsum("bnij,bjk->nbik", F[..., :3], self.T[:, :3, :3])
        t = np.einsum("bnij,bj->nbi", F[..., :3], self.T[:, :3, 3]) + np.swapaxes(F[..., 3], 0, 1)
        eye = coal.Transform3s()
        out = np.zeros(q.shape[0], dtype=bool)
        req = self.req
        calls = 0
        for i in range(q.shape[0]):
            for b, call in enumerate(self.calls):
                calls += 1
                if call(coal.Transform3s(R[i, b], t[i, b]), eye, req, coal.CollisionResult()):
                    out[i] = True
                    break
        self.last_calls = calls
        return out

    def overhead_s(self, q: F64, calls: int) -> float:
        """Wall time [s] of the loop's Python part for ``calls`` body tests (the poses,
        the transform and result objects, no collision call): what the baseline loses to
        Python, an estimate."""
        from backend.planning import frames_fast

        coal = self._coal
        t0 = time.perf_counter()
        F = frames_fast(q, self.robot)[self.frame]
        R = np.einsum("bnij,bjk->nbik", F[..., :3], self.T[:, :3, :3])
        t = np.einsum("bnij,bj->nbi", F[..., :3], self.T[:, :3, 3]) + np.swapaxes(F[..., 3], 0, 1)
        nb = len(self.calls)
        for c in range(calls):
            i, b = divmod(c, nb)
            i %= q.shape[0]
            coal.Transform3s(R[i, b], t[i, b])
            coal.CollisionResult()
        return time.perf_counter() - t0


def point_bvh(points: F64) -> Any:
    """coal OBBRSS BVH of one degenerate triangle per point."""
    from sim.truth_scene import triangle_bvh

    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return triangle_bvh(np.repeat(P[:, None, :], 3, axis=1))


def baseline(cloud_only: CollisionChecker, free: Configs, octree_m: float) -> dict[str, Any]:
    """The coal baselines against the cloud-only checker (env only) on free configurations."""
    import coal

    q = free.q
    n = q.shape[0]
    out: dict[str, Any] = {"n": n, "octree_m": octree_m}
    if n == 0:
        return out
    ref = cloud_only.check(q, self_check=False).collides
    out["planner_env_rate"] = best_rate(lambda: cloud_only.check(q, self_check=False), n)
    out["planner_full_rate"] = best_rate(lambda: cloud_only.check(q), n)
    P = cloud_only.points
    for name, build in (
        ("octree", lambda: coal.makeOctree(np.ascontiguousarray(P), octree_m)),
        ("bvh", lambda: point_bvh(P)),
    ):
        t = time.perf_counter()
        env = build()
        built = time.perf_counter() - t
        b = CoalBaseline(env, cloud_only)
        b.collides(q[: min(20, n)])  # warm-up
        t = time.perf_counter()
        hit = b.collides(q)
        dt = time.perf_counter() - t
        py = b.overhead_s(q, b.last_calls)
        out[name] = {
            "build_s": round(built, 3),
            "rate": n / dt,
            "calls_per_config": b.last_calls / n,
            "python_share": min(py / dt, 1.0),
            "rate_without_python": n / max(dt - py, 1e-9),
            "agree": float(np.mean(hit == ref)),
            "baseline_only": int((hit & ~ref).sum()),
            "planner_only": int((ref & ~hit).sum()),
        }
    out["ratio_octree"] = out["planner_env_rate"] / out["octree"]["rate"]
    out["ratio_bvh"] = out["planner_env_rate"] / out["bvh"]["rate"]
    return out
