"""The planner's collision checker on configurations near the part: false positives and
missed collisions against exact ground truth, throughput, and an exact coal baseline.

``.venv/bin/python -m bench.collision [--quick] [--out FILE]``

For every built-in scene station (``--quick``: three of them) and suite cases
``sim.scenegen.suite_case(0, i)`` for i < 10 (``--quick``: 2) the station's simulated
capture goes through the capture-format round trip, and the planner's checker is built
from it exactly as ``make_plan`` builds it (``backend.planning.plan._checker``: cloud,
unseen-space policy, known-free path, margin 1 cm). Configurations near the part are
drawn the way the planner meets them:

- **contact**: every in-range IK branch of the tool pose on true surface points of the
  region (z = −normal, 4 yaws about it, ``sim.plan_audit.contact_poses``), tcp as the
  contact-patch centre (the region is the near-whole-image rectangle on built-in
  scenes, the case's drawn region on suite cases);
- **lifted**: the same poses 2–10 cm up the normal, every in-range IK branch, no patch;
- **perturbed**: lifted configurations with each joint moved by U(−0.3, 0.3) rad, those
  within the joint ranges, no patch.

Ground truth is ``sim.truth.TruthChecker`` (coal on the same capsules and boxes against
the part's triangles, the obstacles and the floor). A **false positive** is a
configuration the planner calls colliding while the truth, at the planner's margins
(``margin_m`` to the scene, ``self_margin_m`` between bodies) and with the same contact
patch (tool bodies ignore the part within ``patch_radius_m`` of the tcp), calls it free;
its cause is *self* (the planner's hit is a self-collision), *policy* (the planner built
with ``carve=False``, the cloud alone, calls it free: the unseen-space policy made it
collide) or *cloud* (the seen cloud itself, the contact patch's rules included). For a
sample of them the JSON gives the true clearance of the whole configuration
(``TruthChecker.env_clearance``, the smallest over the bodies: on contact
configurations usually the tool's, about 1.7 cm from the part at the patch's edge). A
**missed** collision is a configuration the planner calls free while the truth finds
contact at zero margin (scene or self).

Throughput is configurations per second of ``CollisionChecker.check`` on 10 000
contact configurations (with patch centres) and on 10 000 free-space ones (lifted and
perturbed), best of three after a warm-up. The baseline, in the same run, is coal on the
cloud the checker holds (the points within its reach), one collision object per body,
each body against the environment with ``security_margin`` = the margin, bodies in
order from the tool to the shoulder, stopping at the first hit: (1) the cloud as a
``coal.OcTree`` at the checker's exact-stage voxel (3 mm: exact on the voxelised cloud,
up to 2.6 mm more conservative than the points), (2) the cloud as an OBBRSS BVH of one
degenerate triangle per point (exact on the points). It runs on 500 free
configurations against the checker built with ``carve=False`` and ``self_check=False``
(the cloud only, as the baseline sees it); the table gives both rates, the ratio and the
agreement. Prints one row per station and a summary; writes
``bench/results/collision.json``.
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from backend.perception.capture import Capture as BackendCapture  # noqa: E402
from backend.planning.collision import CollisionChecker  # noqa: E402
from backend.robot import UR10E, RobotDescription, ToolCalibration  # noqa: E402
from sim.capture import Capture  # noqa: E402
from sim.truth import TruthChecker  # noqa: E402
from sim.world import World  # noqa: E402

F64 = NDArray[np.float64]
Bool = NDArray[np.bool_]

BUILTIN = {
    "aerofoil": 2,
    "bowl": 1,
    "cfrp_plate": 2,
    "holed_plate": 1,
    "hull_section": 3,
    "sphere": 1,
}
"""Built-in scenes and their station counts."""
QUICK_BUILTIN = (("cfrp_plate", 0), ("hull_section", 0), ("bowl", 0))
SUITE_SEED = 0
GOAL_FP = 0.02
GOAL_RATE = 100_000.0
MARGIN_M = 0.01
TOOL = "cw_probe"
KINDS = ("contact", "lifted", "perturbed")


@dataclass(frozen=True)
class Sizes:
    """How many configurations a station gets.

    Attributes:
        points: True surface points sampled on a built-in scene's region.
        contact: Contact configurations checked against the truth.
        lifted: Lifted configurations checked against the truth.
        perturbed: Perturbed configurations checked against the truth.
        batch: Configurations per throughput batch.
        baseline: Free configurations the baseline runs on.
        suite_cases: Suite cases (indices 0 …).
        clearance: Most false positives per station whose true clearance is measured.
    """

    points: int
    contact: int
    lifted: int
    perturbed: int
    batch: int
    baseline: int
    suite_cases: int
    clearance: int


FULL = Sizes(1000, 1500, 750, 750, 10_000, 500, 10, 150)
QUICK = Sizes(600, 600, 300, 300, 10_000, 300, 2, 60)


@dataclass(frozen=True)
class Station:
    """One capture to measure on.

    Attributes:
        name: ``scene/stK`` or the suite case's name.
        world: The true scene.
        station: Station index in ``world``.
        capture: The simulated capture (truth side).
        backend_capture: The same capture as the planner reads it.
        points: (M, 3) true surface points of the region [m, base frame].
        normals: (M, 3) their outward unit normals.
        truth: Exact checker of the station's true scene.
    """

    name: str
    world: World
    station: int
    capture: Capture
    backend_capture: BackendCapture
    points: F64
    normals: F64
    truth: TruthChecker


@dataclass(frozen=True)
class Configs:
    """Configurations of one kind, with contact-patch centres (None: free space)."""

    q: F64
    patch: F64 | None

    def take(self, idx: NDArray[np.int64]) -> Configs:
        return Configs(self.q[idx], None if self.patch is None else self.patch[idx])

    def __len__(self) -> int:
        return int(self.q.shape[0])


# -- stations ---------------------------------------------------------------------------
def _round_trip(cap: Capture) -> BackendCapture:
    from backend.perception.capture import load_capture
    from sim.capture import write_capture

    with tempfile.TemporaryDirectory() as tmp:
        write_capture(cap, tmp)
        return load_capture(tmp)


def near_whole(width: int, height: int) -> tuple[int, int, int, int]:
    """The rectangle 5 % in from each image edge, ``(u0, v0, u1, v1)`` inclusive [px]
    (the planning table's near-whole-image region)."""
    return (
        round(0.05 * width) - 1,
        round(0.05 * height) - 1,
        round(0.95 * width) - 1,
        round(0.95 * height) - 1,
    )


def builtin_station(scene: str, station: int, n_points: int) -> Station:
    """A built-in scene station with the near-whole-image rectangle as its region."""
    from sim.capture import capture_station
    from sim.plan_audit import cast_region
    from sim.scene import load_scene

    world = World(load_scene(scene))
    cap = capture_station(world, station)
    H, W = cap.depth_m.shape
    u0, v0, u1, v1 = near_whole(W, H)
    mask = np.zeros((H, W), dtype=bool)
    mask[v0 : v1 + 1, u0 : u1 + 1] = True
    n4 = cast_region(world, station, cap, mask, 4)[0].shape[0]
    stride = max(2, round(4.0 * float(np.sqrt(max(n4, 1) / float(n_points)))))
    pts, nrm, _ = cast_region(world, station, cap, mask, stride)
    truth = TruthChecker(world, station, tool=TOOL, max_margin_m=0.05)
    return Station(f"{scene}/st{station}", world, station, cap, _round_trip(cap), pts, nrm, truth)


@functools.lru_cache(maxsize=1)
def _case_fingerprint() -> str:
    """The case generator's source fingerprint, taken once per run."""
    from sim.case_store import fingerprint

    return fingerprint()[:16]


def suite_station(index: int) -> Station:
    """Suite case ``index`` of seed 0, read from a case store when one holds it (the
    planning suite's, then this benchmark's own, where new draws are saved)."""
    from sim.case_store import load_case, save_case
    from sim.scenegen import TRUTH_POINTS, suite_case

    fp = _case_fingerprint()
    leaf = f"s{SUITE_SEED}_c{index}_p{TRUTH_POINTS}"
    stores = [
        ROOT / "bench" / "results" / "planning_suite_cases" / fp / leaf,
        ROOT / "bench" / "results" / "collision_cases" / fp / leaf,
    ]
    hit = next((d for d in stores if (d / "case.json").is_file()), None)
    if hit is not None:
        case = load_case(hit)
    else:
        case = suite_case(SUITE_SEED, index)
        save_case(case, stores[-1])
    truth = case.checker
    assert isinstance(truth, TruthChecker)
    return Station(
        case.name,
        case.world,
        case.station,
        case.capture,
        case.backend_capture(),
        case.truth.points,
        case.truth.normals,
        truth,
    )


def planner_checkers(
    st: Station, tool: ToolCalibration, robot: RobotDescription
) -> tuple[CollisionChecker, CollisionChecker]:
    """The planner's checker of the capture (``make_plan``'s) and the same without the
    unseen-space policy (the cloud only)."""
    from backend.perception.cloud import cloud_from_capture
    from backend.planning.plan import _checker

    cloud = cloud_from_capture(st.backend_capture)
    kw: dict[str, Any] = {
        "tool": tool,
        "robot": robot,
        "margin_m": MARGIN_M,
        "cell": None,
    }
    return (
        _checker(cloud, st.backend_capture, carve=True, **kw),
        _checker(cloud, st.backend_capture, carve=False, **kw),
    )


# -- configurations ---------------------------------------------------------------------
def in_range(q: F64, robot: RobotDescription) -> Bool:
    """(N,) True where configurations (N, 6) lie within the joint ranges (finite)."""
    return np.asarray(np.all(np.isfinite(q) & (q >= robot.q_min) & (q <= robot.q_max), axis=1))


def _ik_all(
    T: F64, tool: ToolCalibration, robot: RobotDescription
) -> tuple[F64, NDArray[np.int64]]:
    """Every in-range IK branch of tcp poses (K, 4, 4): configurations (L, 6) and the pose
    each belongs to (L,)."""
    from backend.robot import ik_tcp

    ik = ik_tcp(T, tool, robot=robot)
    q = ik.q.reshape(-1, 6)
    owner = np.repeat(np.arange(T.shape[0]), ik.q.shape[1])
    ok = ik.valid.reshape(-1) & in_range(q, robot)
    return q[ok], owner[ok]


def near_part_configs(
    points: F64,
    normals: F64,
    ref: F64,
    tool: ToolCalibration,
    robot: RobotDescription,
    rng: np.random.Generator,
    n_perturbed: int,
) -> dict[str, Configs]:
    """The pools of contact, lifted and perturbed configurations (see the module)."""
    from sim.plan_audit import contact_poses

    T = contact_poses(points, normals, ref).reshape(-1, 4, 4)
    q_c, own = _ik_all(T, tool, robot)
    contact = Configs(q_c, T[own, :3, 3])
    lift = rng.uniform(0.02, 0.10, size=T.shape[0])
    Tl = T.copy()
    Tl[:, :3, 3] -= lift[:, None] * T[:, :3, 2]  # tool z is −normal
    q_l, _ = _ik_all(Tl, tool, robot)
    lifted = Configs(q_l, None)
    if len(q_l) == 0:
        return {"contact": contact, "lifted": lifted, "perturbed": Configs(q_l, None)}
    draw = q_l[rng.integers(0, len(q_l), size=2 * n_perturbed)]
    qp = draw + rng.uniform(-0.3, 0.3, size=draw.shape)
    qp = qp[in_range(qp, robot)][:n_perturbed]
    return {"contact": contact, "lifted": lifted, "perturbed": Configs(qp, None)}


def subsample(c: Configs, n: int, rng: np.random.Generator) -> Configs:
    """At most n of the configurations, drawn without replacement."""
    if len(c) <= n:
        return c
    return c.take(np.sort(rng.choice(len(c), size=n, replace=False)))


def resample(c: Configs, n: int, rng: np.random.Generator) -> Configs:
    """Exactly n of the configurations, drawn with replacement."""
    return c.take(rng.integers(0, len(c), size=n))


def concat(parts: list[Configs]) -> Configs:
    """Free-space pools joined (none has a patch)."""
    return Configs(np.concatenate([p.q for p in parts]), None)


# -- accuracy ---------------------------------------------------------------------------
def accuracy(
    st: Station, checker: CollisionChecker, cloud_only: CollisionChecker, c: Configs, n_clear: int
) -> dict[str, Any]:
    """False positives and missed collisions of the planner's checker on one kind."""
    n = len(c)
    out: dict[str, Any] = {"n": n}
    if n == 0:
        return out | {"fp": 0, "missed": 0, "collides": 0}
    res = checker.check(c.q, patch_centers=c.patch)
    res0 = cloud_only.check(c.q, patch_centers=c.patch)
    col = res.collides
    truth = st.truth
    rho = checker.patch_radius_m
    fp = np.zeros(n, dtype=bool)
    i = np.nonzero(col)[0]
    if i.size:
        sub = c.take(i)
        hit = truth.collides(
            sub.q,
            margin_m=checker.margin_m,
            patch_centers=sub.patch,
            patch_radius_m=rho,
            self_margin_m=checker.self_margin_m,
        )
        fp[i] = ~hit
    missed = np.zeros(n, dtype=bool)
    j = np.nonzero(~col)[0]
    if j.size:
        sub = c.take(j)
        missed[j] = truth.collides(
            sub.q, margin_m=0.0, patch_centers=sub.patch, patch_radius_m=rho, self_margin_m=0.0
        )
    self_fp = fp & res.self_collision
    policy_fp = fp & ~res.self_collision & ~res0.collides
    cloud_fp = fp & ~res.self_collision & res0.collides
    names = checker.body_names
    bodies = Counter(names[b] for b in res.body[fp & ~res.self_collision])
    out.update(
        collides=int(col.sum()),
        collides_cloud_only=int(res0.collides.sum()),
        fp=int(fp.sum()),
        fp_policy=int(policy_fp.sum()),
        fp_cloud=int(cloud_fp.sum()),
        fp_self=int(self_fp.sum()),
        fp_bodies=dict(bodies.most_common(6)),
        missed=int(missed.sum()),
    )
    # how far the false positives really are from the scene (env ones, a sample)
    k = np.nonzero(fp & ~res.self_collision)[0]
    if k.size:
        k = k[:n_clear]
        sub = c.take(k)
        d = truth.env_clearance(sub.q, patch_centers=sub.patch, patch_radius_m=rho)
        cause = np.where(policy_fp[k], "policy", "cloud")
        out["fp_clearance_m"] = {
            cz: [round(float(x), 4) for x in np.percentile(d[cause == cz], [0, 50, 100])]
            for cz in ("policy", "cloud")
            if np.any(cause == cz)
        }
    if missed.any():
        m = np.nonzero(missed)[0][:20]
        out["missed_examples"] = [
            {
                "q": [round(float(x), 6) for x in c.q[t]],
                "patch": None if c.patch is None else [round(float(x), 6) for x in c.patch[t]],
            }
            for t in m
        ]
    return out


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
        from backend.planning.geometry import frames_fast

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
        from backend.planning.geometry import frames_fast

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
    import coal

    V = np.ascontiguousarray(points, dtype=np.float64)
    F = np.ascontiguousarray(np.repeat(np.arange(V.shape[0])[:, None], 3, axis=1), dtype=np.int64)
    m = coal.BVHModelOBBRSS()
    m.beginModel(F.shape[0], V.shape[0])
    m.addVertices(V)
    m.addTriangles(F)
    m.endModel()
    return m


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


# -- one station ------------------------------------------------------------------------
def run_station(st: Station, sizes: Sizes, seed: int) -> dict[str, Any]:
    """Accuracy, throughput and baseline of one station."""
    from backend.robot import load_tool_calibration

    t0 = time.perf_counter()
    tool = load_tool_calibration(TOOL)
    robot = UR10E
    rng = np.random.default_rng(seed)
    checker, cloud_only = planner_checkers(st, tool, robot)
    ref = st.capture.T_base_camera[:3, 0]
    pools = near_part_configs(
        st.points, st.normals, ref, tool, robot, rng, max(sizes.batch, sizes.perturbed)
    )
    want = {"contact": sizes.contact, "lifted": sizes.lifted, "perturbed": sizes.perturbed}
    sample = {k: subsample(pools[k], want[k], rng) for k in KINDS}
    row: dict[str, Any] = {
        "station": st.name,
        "n_points": int(st.points.shape[0]),
        "pool": {k: len(pools[k]) for k in KINDS},
        "cloud_points": int(checker.points.shape[0]),
    }
    acc = {k: accuracy(st, checker, cloud_only, sample[k], sizes.clearance) for k in KINDS}
    t1 = time.perf_counter()
    free_pool = concat([pools["lifted"], pools["perturbed"]])
    rate: dict[str, float] = {}
    if len(pools["contact"]) and len(free_pool):
        rate = throughput(
            checker,
            resample(pools["contact"], sizes.batch, rng),
            resample(free_pool, sizes.batch, rng),
        )
    t2 = time.perf_counter()
    free_sample = concat([sample["lifted"], sample["perturbed"]])
    base = baseline(cloud_only, subsample(free_sample, sizes.baseline, rng), 0.003)
    n = sum(a["n"] for a in acc.values())
    fp = sum(a["fp"] for a in acc.values())
    row.update(
        accuracy=acc,
        n=n,
        fp=fp,
        fp_share=fp / n if n else 0.0,
        missed=sum(a["missed"] for a in acc.values()),
        throughput=rate,
        baseline=base,
        seconds={
            "accuracy": round(t1 - t0, 2),
            "throughput": round(t2 - t1, 2),
            "baseline": round(time.perf_counter() - t2, 2),
        },
    )
    return row


# -- report -----------------------------------------------------------------------------
def sources() -> dict[str, str]:
    """The git commit and SHA-256 (16 hex) of the checker's sources as measured (the
    working tree may differ from the commit)."""
    import hashlib
    import subprocess

    out: dict[str, str] = {}
    try:
        out["git_head"] = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        out["git_head"] = "unknown"
    for f in sorted((ROOT / "backend" / "planning").glob("*.py")):
        out[str(f.relative_to(ROOT))] = hashlib.sha256(f.read_bytes()).hexdigest()[:16]
    return out


def _pct(a: int, n: int) -> str:
    return f"{100.0 * a / n:5.2f}" if n else "    -"


HEADER = (
    f"{'station':<18} {'n':>5} {'coll%':>5} {'FP%':>5} {'FPc%':>5} {'FPf%':>5} "
    f"{'pol/cld/self':>12} {'miss':>4} {'cont/s':>7} {'free/s':>7} {'env/s':>7} "
    f"{'oct/s':>6} {'bvh/s':>5} {'x oct':>6} {'agree o/b':>11}"
)


def line(row: dict[str, Any]) -> str:
    a = row["accuracy"]
    n = row["n"]
    nc = a["contact"]["n"]
    fpc = a["contact"]["fp"]
    nf = a["lifted"]["n"] + a["perturbed"]["n"]
    fpf = a["lifted"]["fp"] + a["perturbed"]["fp"]
    col = sum(x.get("collides", 0) for x in a.values())
    causes = "/".join(
        str(sum(x.get(f"fp_{c}", 0) for x in a.values())) for c in ("policy", "cloud", "self")
    )
    r = row["throughput"]
    b = row["baseline"]

    def k(x: float | None) -> str:
        return "-" if x is None else f"{x / 1e3:.1f}k"

    agree = (
        f"{100 * b['octree']['agree']:.1f}/{100 * b['bvh']['agree']:.1f}" if "octree" in b else "-"
    )
    return (
        f"{row['station']:<18} {n:>5} {_pct(col, n)} {_pct(row['fp'], n)} {_pct(fpc, nc)} "
        f"{_pct(fpf, nf)} {causes:>12} {row['missed']:>4} {k(r.get('contact')):>7} "
        f"{k(r.get('free')):>7} {k(b.get('planner_env_rate')):>7} "
        f"{k(b.get('octree', {}).get('rate')):>6} {b.get('bvh', {}).get('rate', 0):>5.0f} "
        f"{b.get('ratio_octree', float('nan')):>6.2f} {agree:>11}"
    )


def summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    n = sum(r["n"] for r in rows)
    fp = sum(r["fp"] for r in rows)
    missed = sum(r["missed"] for r in rows)
    worst = max(rows, key=lambda r: r["fp_share"])
    rc = [r["throughput"]["contact"] for r in rows if "contact" in r["throughput"]]
    rf = [r["throughput"]["free"] for r in rows if "free" in r["throughput"]]
    bo = [r["baseline"]["octree"]["rate"] for r in rows if "octree" in r["baseline"]]
    bb = [r["baseline"]["bvh"]["rate"] for r in rows if "bvh" in r["baseline"]]
    pe = [r["baseline"]["planner_env_rate"] for r in rows if "octree" in r["baseline"]]
    causes = {
        c: sum(x.get(f"fp_{c}", 0) for r in rows for x in r["accuracy"].values())
        for c in ("policy", "cloud", "self")
    }
    by_kind = {
        k: {
            "n": sum(r["accuracy"][k]["n"] for r in rows),
            "fp": sum(r["accuracy"][k]["fp"] for r in rows),
            "missed": sum(r["accuracy"][k]["missed"] for r in rows),
        }
        for k in KINDS
    }
    med = lambda v: float(np.median(v)) if v else None  # noqa: E731
    octs = [r["baseline"]["octree"] for r in rows if "octree" in r["baseline"]]
    return {
        "stations": len(rows),
        "n": n,
        "fp": fp,
        "fp_share": fp / n if n else 0.0,
        "fp_causes": causes,
        "by_kind": by_kind,
        "worst_station": worst["station"],
        "worst_fp_share": worst["fp_share"],
        "stations_over_fp_goal": [r["station"] for r in rows if r["fp_share"] > GOAL_FP],
        "missed": missed,
        "rate_contact_median": med(rc),
        "rate_contact_min": min(rc) if rc else None,
        "rate_free_median": med(rf),
        "rate_free_min": min(rf) if rf else None,
        "baseline_octree_median": med(bo),
        "baseline_bvh_median": med(bb),
        "planner_env_median": med(pe),
        "ratio_octree_median": med([p / o for p, o in zip(pe, bo, strict=True)]),
        "ratio_bvh_median": med([p / o for p, o in zip(pe, bb, strict=True)]),
        "baseline_octree_calls_median": med([o["calls_per_config"] for o in octs]),
        "baseline_python_share_median": med([o["python_share"] for o in octs]),
        "baseline_octree_no_python_median": med([o["rate_without_python"] for o in octs]),
        "goals": {
            "missed == 0": missed == 0,
            f"FP <= {GOAL_FP:.0%} (pooled)": fp / n <= GOAL_FP if n else False,
            f"FP <= {GOAL_FP:.0%} (every station)": worst["fp_share"] <= GOAL_FP,
            f"rate >= {GOAL_RATE:.0f}/s (contact, every station)": bool(rc)
            and min(rc) >= GOAL_RATE,
            f"rate >= {GOAL_RATE:.0f}/s (free, every station)": bool(rf) and min(rf) >= GOAL_RATE,
        },
    }


def print_summary(s: dict[str, Any]) -> None:
    def k(x: float | None) -> str:
        return "-" if x is None else f"{x / 1e3:.1f}k/s"

    print(
        f"\n{s['stations']} stations, {s['n']} configurations near the part: "
        f"false positives {s['fp']} ({100 * s['fp_share']:.2f} %; policy {s['fp_causes']['policy']}, "
        f"cloud {s['fp_causes']['cloud']}, self {s['fp_causes']['self']}), worst "
        f"{s['worst_station']} {100 * s['worst_fp_share']:.2f} %; missed {s['missed']}"
    )
    for kind, v in s["by_kind"].items():
        print(f"  {kind:<9} n {v['n']:>6}  FP {_pct(v['fp'], v['n'])} %  missed {v['missed']}")
    print(
        f"throughput (best of 3, batches of 10k): contact median {k(s['rate_contact_median'])} "
        f"(min {k(s['rate_contact_min'])}), free median {k(s['rate_free_median'])} "
        f"(min {k(s['rate_free_min'])})"
    )
    print(
        f"baseline (free configs, cloud only, env only): planner {k(s['planner_env_median'])}, "
        f"coal octree {k(s['baseline_octree_median'])} (planner x{s['ratio_octree_median']:.2f}), "
        f"coal point BVH {k(s['baseline_bvh_median'])} (planner x{s['ratio_bvh_median']:.1f})"
    )
    if s.get("baseline_python_share_median") is not None:
        print(
            f"  coal octree: {s['baseline_octree_calls_median']:.1f} body tests per "
            f"configuration, Python's share of its time about "
            f"{100 * s['baseline_python_share_median']:.0f} % (without it "
            f"{k(s['baseline_octree_no_python_median'])})"
        )
    for g, ok in s["goals"].items():
        print(f"  [{'pass' if ok else 'FAIL'}] {g}")


def stations_to_run(quick: bool) -> list[tuple[str, int]]:
    """(scene, station) of the built-in rows; suite rows are ("", index)."""
    builtin = (
        list(QUICK_BUILTIN) if quick else [(s, k) for s, n in BUILTIN.items() for k in range(n)]
    )
    sizes = QUICK if quick else FULL
    return builtin + [("", i) for i in range(sizes.suite_cases)]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description="False positives and missed collisions of the planner's collision "
        "checker near the part against exact ground truth, its throughput, and a coal "
        "baseline (see the module docstring)."
    )
    ap.add_argument("--quick", action="store_true", help="3 built-in stations, 2 suite cases")
    ap.add_argument("--seed", type=int, default=0, help="seed of the configuration draws")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "collision.json")
    args = ap.parse_args(argv)
    sizes = QUICK if args.quick else FULL
    src = sources()
    rows: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    print(HEADER)
    for scene, k in stations_to_run(args.quick):
        t = time.perf_counter()
        st = builtin_station(scene, k, sizes.points) if scene else suite_station(k)
        setup = time.perf_counter() - t
        row = run_station(st, sizes, args.seed)
        row["seconds"]["setup"] = round(setup, 2)
        rows.append(row)
        print(line(row), flush=True)
    s = summary(rows)
    print_summary(s)
    changed = sorted(k for k, v in sources().items() if src.get(k) != v)
    if changed:
        print(f"note: these sources changed while the benchmark ran: {', '.join(changed)}")
    src["changed_during_run"] = ",".join(changed)
    print(f"({time.perf_counter() - t0:.0f} s)")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps(
            {
                "sizes": sizes.__dict__,
                "seed": args.seed,
                "sources": src,
                "summary": s,
                "rows": rows,
            },
            indent=1,
            default=float,
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
