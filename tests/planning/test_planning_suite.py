"""The randomised planning suite's goals on its first cases (issue 10; bench/planning_suite.py).

Cases 0..N_CASES-1 of seed 0 of ``sim.scenegen.suite_case``, each planned with the
planner's defaults and judged from the plan document against exact ground truth
(``sim.plan_eval.audit_plan``). The goals: no colliding motion, no configuration outside
the joint ranges, coverage of the reachable true surface ≥ 97 % median and ≥ 90 % in
every case, an approach wherever one exists. Those the planner does not meet yet are
expected failures (not strict: issue 10 stays open until they pass), and each has a
guard that fails when a case that met it stops doing so (the measured state of the
planner, docs/planning-suite.md). Definitions: docs/planning-suite.md.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

pytestmark = [pytest.mark.slow, pytest.mark.timeout(1800)]  # 20 cases are planned in setup

SEED = 0
N_CASES = 20
COLLIDING = {2, 3, 7, 19}
"""Cases whose plan has a colliding motion (measured: obstacles and surface out of view)."""
NO_APPROACH = {7}
"""Cases without a planned approach (none exists for 7: the audit finds none either)."""
LOW_COVERAGE = {19}
"""Cases below 90 % coverage of the reachable true surface."""
GOAL_UNMET = "issue 10: goal not met yet on these cases (docs/planning-suite.md)"


@pytest.fixture(scope="module")
def rows() -> list[dict[str, Any]]:
    from bench.planning_suite import case_line, run_case

    out = []
    for i in range(N_CASES):  # the suite's own cases: the bench's first rows
        row = run_case(SEED, i)
        print(case_line(row))
        out.append(row)
    return out


def failed(rows: list[dict[str, Any]], bad: Any) -> list[str]:
    return [f"{r['name']} ({r['draw']['kind']})" for r in rows if bad(r)]


def test_every_case_has_a_plan(rows: list[dict[str, Any]]) -> None:
    assert not failed(rows, lambda r: r["plan_error"]), [r["plan_error"] for r in rows]


@pytest.mark.xfail(reason=GOAL_UNMET, strict=False)
def test_no_motion_collides(rows: list[dict[str, Any]]) -> None:
    ok = [r for r in rows if not r["plan_error"]]
    hits = {
        r["name"]: r["audit"]["collisions"] for r in ok if any(r["audit"]["collisions"].values())
    }
    assert not hits


def test_every_configuration_is_within_the_joint_ranges(rows: list[dict[str, Any]]) -> None:
    ok = [r for r in rows if not r["plan_error"]]
    assert not {r["name"]: r["audit"]["out_of_range"] for r in ok if r["audit"]["out_of_range"]}


@pytest.mark.xfail(reason=GOAL_UNMET, strict=False)
def test_coverage_of_the_reachable_surface(rows: list[dict[str, Any]]) -> None:
    cov = np.array([0.0 if r["plan_error"] else r["audit"]["coverage"] for r in rows])
    assert np.median(cov) >= 0.97, cov.round(3).tolist()
    assert cov.min() >= 0.90, failed(
        rows, lambda r: r["plan_error"] or r["audit"]["coverage"] < 0.9
    )


def test_an_approach_wherever_one_exists(rows: list[dict[str, Any]]) -> None:
    ok = [r for r in rows if not r["plan_error"]]
    missing = [
        r["name"] for r in ok if r["audit"]["approach_exists"] and not r["audit"]["approach_found"]
    ]
    assert not missing
    assert sum(r["audit"]["approach_exists"] for r in ok) >= N_CASES // 2  # the goal is tested


def _index(r: dict[str, Any]) -> int:
    return int(r["index"])


def test_no_other_case_collides(rows: list[dict[str, Any]]) -> None:
    hit = {
        _index(r) for r in rows if not r["plan_error"] and any(r["audit"]["collisions"].values())
    }
    assert hit <= COLLIDING, f"newly colliding: {sorted(hit - COLLIDING)}"


def test_no_other_case_loses_its_approach(rows: list[dict[str, Any]]) -> None:
    lost = {_index(r) for r in rows if not r["plan_error"] and not r["audit"]["approach_found"]}
    assert lost <= NO_APPROACH, f"newly without an approach: {sorted(lost - NO_APPROACH)}"


def test_median_coverage_and_no_other_case_below_90(rows: list[dict[str, Any]]) -> None:
    cov = {_index(r): 0.0 if r["plan_error"] else r["audit"]["coverage"] for r in rows}
    assert np.median(list(cov.values())) >= 0.97
    low = {i for i, c in cov.items() if c < 0.9}
    assert low <= LOW_COVERAGE, f"newly below 90 %: {sorted(low - LOW_COVERAGE)}"
