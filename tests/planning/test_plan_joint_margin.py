"""Planned scan configurations keep clear of the joint limits by the executor's margin."""

from __future__ import annotations

import dataclasses

import numpy as np

from backend.control import SafetyLimits
from backend.planning import JOINT_RANGE_MARGIN_RAD, make_plan
from backend.robot import UR10E
from tests.planning.conftest import HullCase


def test_no_planned_configuration_lies_at_a_joint_limit(hull_case: HullCase) -> None:
    # The executor stops 0.02 rad before a limit and departs from the planned
    # configurations in contact; a plan that puts a joint at its limit cannot be run.
    # Put the wrist's (joint 5, the tool's yaw) lower limit 0.01 rad below the lowest value
    # the plan with the full ranges gives it: the planner must keep off it (another wrap).
    free = np.asarray(make_plan(hull_case.capture, hull_case.roi).joint_path)
    lo = UR10E.q_min.copy()
    lo[5] = free[:, 5].min() - 0.01
    robot = dataclasses.replace(UR10E, q_min=lo)
    plan = make_plan(hull_case.capture, hull_case.roi, robot=robot)
    Q = np.asarray(plan.joint_path)
    assert len(Q) > 0.8 * len(free)  # measured 0.87-0.9: the moved limit costs some waypoints
    inner_lo = robot.q_min + JOINT_RANGE_MARGIN_RAD - 1e-9
    inner_hi = robot.q_max - JOINT_RANGE_MARGIN_RAD + 1e-9
    assert np.all((inner_lo <= Q) & (inner_hi >= Q))
    # the protective stop's margin is inside the planner's
    assert SafetyLimits().joint_margin_rad < JOINT_RANGE_MARGIN_RAD
