"""The stations and configurations ``bench.collision`` measures on.

Built-in scene stations (their near-whole-image region) and planning-suite cases, each a
simulated capture read back in the capture format with its true scene; the planner's
checkers built from the capture as ``make_plan`` builds them; and the pools of contact,
lifted and perturbed configurations near the part (see ``bench.collision``).
"""

from __future__ import annotations

import functools
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from backend.core.arrays import F64, Bool  # noqa: E402
from backend.perception import Capture as BackendCapture  # noqa: E402
from backend.planning import CollisionChecker  # noqa: E402
from backend.robot import RobotDescription, ToolCalibration  # noqa: E402
from sim.capture import Capture  # noqa: E402
from sim.truth import TruthChecker  # noqa: E402
from sim.world import World  # noqa: E402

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
    from backend.perception import load_capture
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
    from backend.perception import cloud_from_capture
    from backend.planning import plan_checker as _checker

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
