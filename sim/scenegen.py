"""Random planning cases: a scene, its station and an operator region, checked to be valid.

A case is drawn from a seeded generator in three steps (distributions and reasons in
docs/planning-suite.md):

1. the scene (:func:`draw_scene`): a part kind with random parameters and paint, the
   support it stands on, 0–3 obstacles near it that do not touch it, and one robot
   station facing it at a random stand-off, height and yaw;
2. the capture (``sim.capture.capture_station``) and a region on its colour image
   (:func:`draw_region`): a rectangle or polygon from about 30 % of the visible part to
   nearly the whole image, with or without inner hole polygons (even-odd rule);
3. the checks: the capture found a collision-free camera pose, and the robot reaches at
   least ``min_reachable_share`` of the region's true surface
   (:func:`sim.plan_audit.region_truth`).

An invalid draw is redrawn from the same generator, so case ``i`` of seed ``s``
(:func:`suite_case`) is always the same scene; :attr:`Case.rejected` says why the
draws before it were refused.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from backend.perception import Capture as BackendCapture
from backend.perception import Roi, load_capture

from .capture import Capture, capture_station, write_capture
from .errors import SimError
from .plan_audit import ExactChecker, RegionTruth, region_truth
from .region_draw import RegionDraw, draw_region
from .scene import Scene
from .scene_draw import draw_scene
from .world import World, build_world

CheckerFactory = Callable[[World, int], ExactChecker]

MIN_REACHABLE_SHARE = 0.25
"""A case is valid when the robot reaches at least this share of its region's true surface."""
MIN_REGION_AREA_PX = 20_000
"""... and at least this many of the region's pixels see the part."""
TRUTH_POINTS = 1000
"""About how many true surface points sample a region (coverage in steps of 0.1 %; its
binomial standard error at 97 % is 0.5 %)."""
MAX_MARGIN_M = 0.02
"""Largest clearance the suite's exact checks ask for [m] (the planner's margin is 1 cm)."""


@dataclass(frozen=True)
class Case:
    """A valid planning case with its ground truth.

    Attributes:
        name: Case name (also the scene's name).
        scene: The scene (station 0 is the case's station).
        world: The scene built.
        capture: The station's simulated capture (collision-free camera pose).
        region: The operator region drawn on the capture's image.
        truth: The region's true surface and which of it the robot can reach.
        checker: The exact checker of the station's true scene the truth was made with.
        draw: What was drawn (part kind, obstacle kinds, station offsets, ...).
        rejected: Why each earlier draw of this case was refused, in order.
    """

    name: str
    scene: Scene
    world: World
    capture: Capture
    region: RegionDraw
    truth: RegionTruth
    checker: ExactChecker
    draw: dict[str, Any]
    rejected: tuple[str, ...]

    @property
    def station(self) -> int:
        return 0

    @property
    def roi(self) -> Roi:
        return self.region.roi

    @property
    def redraws(self) -> int:
        """How many invalid draws were redrawn before this case."""
        return len(self.rejected)

    def backend_capture(self) -> BackendCapture:
        """The capture as the planner reads it (through the capture-format round trip)."""
        with tempfile.TemporaryDirectory() as tmp:
            write_capture(self.capture, tmp)
            return load_capture(tmp)


def default_checker(world: World, station: int) -> ExactChecker:
    """The exact checker of the true scene (``sim.truth.TruthChecker``), its pre-filter
    built for margins up to :data:`MAX_MARGIN_M`."""
    from .truth import TruthChecker

    checker: ExactChecker = TruthChecker(world, station, max_margin_m=MAX_MARGIN_M)
    return checker


def random_case(
    rng: np.random.Generator,
    *,
    name: str = "case",
    checker: CheckerFactory = default_checker,
    margin_m: float = 0.01,
    min_reachable_share: float = MIN_REACHABLE_SHARE,
    target_points: int = TRUTH_POINTS,
    max_draws: int = 40,
) -> Case:
    """Draw scenes from ``rng`` until one is a valid case.

    Args:
        rng: The generator; every random choice comes from it, in a fixed order.
        name: Name of the case and its scene.
        checker: Builds the exact checker of a world's station.
        margin_m: Clearance the reachability test asks for [m] (the planner's margin).
        min_reachable_share: Smallest reachable share of the region's true surface.
        target_points: About how many true surface points sample the region (part of the
            case's definition: the reach test that validates a draw uses them).
        max_draws: Give up after this many invalid draws.

    Raises:
        SimError: If ``max_draws`` draws in a row were invalid.
    """
    rejected: list[str] = []
    for _ in range(max_draws):
        scene, info = draw_scene(rng, name)
        world = build_world(scene)
        cap_seed = int(rng.integers(2**31))
        try:
            cap = capture_station(world, 0, seed=cap_seed)
        except SimError as exc:
            rejected.append(f"capture: {exc.message}")
            continue
        region = draw_region(rng, world, 0, cap)
        if region is None:
            rejected.append("view: the part covers too little of the image")
            continue
        exact = checker(world, 0)
        truth = region_truth(
            world,
            0,
            cap,
            region.roi,
            checker=exact,
            margin_m=margin_m,
            target_points=target_points,
        )
        if truth.part_area_px < MIN_REGION_AREA_PX:
            rejected.append(f"region: {truth.part_area_px} px on the part")
            continue
        if truth.reachable_share < min_reachable_share:
            rejected.append(f"reach: {truth.reachable_share:.0%} of the region reachable")
            continue
        info = {**info, "capture_seed": cap_seed, **region.info()}
        return Case(name, scene, world, cap, region, truth, exact, info, tuple(rejected))
    raise SimError(
        f"no valid case in {max_draws} draws; the last refusals: {rejected[-3:]}",
        field="max_draws",
    )


def suite_case(seed: int, index: int, **kwargs: Any) -> Case:
    """Case ``index`` of suite seed ``seed`` (its generator is ``default_rng([seed, index])``).

    Args:
        seed: Suite seed.
        index: Case number.
        **kwargs: Passed to :func:`random_case`.
    """
    rng = np.random.default_rng([int(seed), int(index)])
    return random_case(rng, name=f"gen_s{seed}_c{index}", **kwargs)


__all__ = [
    "MAX_MARGIN_M",
    "MIN_REACHABLE_SHARE",
    "MIN_REGION_AREA_PX",
    "TRUTH_POINTS",
    "Case",
    "CheckerFactory",
    "default_checker",
    "random_case",
    "suite_case",
]
