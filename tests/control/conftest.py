"""Shared scan runs on the MuJoCo cell (module-scoped: a closed-loop run costs seconds)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from backend.control import ContactScanner, ScanConfig, ScanResult, plan_from_dict
from backend.control import start_configuration as planned_start
from sim.cell import SimCell, build_cell
from sim.faults import Faults
from sim.scan_truth import TruthLog
from sim.truth_plan import start_configuration, truth_raster_plan


@dataclass
class Run:
    cell: SimCell
    plan_doc: dict[str, Any]
    result: ScanResult
    truth: TruthLog


def run_plan(
    scene: str,
    station: int,
    doc: dict[str, Any],
    *,
    speed: float = 0.03,
    faults: Faults | None = None,
    ut_spacing: float = 0.003,
    cell: SimCell | None = None,
) -> Run:
    """Execute a plan document in a fresh MuJoCo cell, logging the contact ground truth."""
    plan = plan_from_dict(doc)
    if plan.transfers is not None:
        # a planner plan: the robot stands where the capture was taken
        cell = cell or build_cell(scene, station, faults=faults, q0=planned_start(plan))
    else:
        # a ground-truth fixture: put the robot at its start
        cell = cell or build_cell(scene, station, faults=faults)
        cell.reset_robot(start_configuration(cell, plan))
    truth = TruthLog(cell)
    scanner = ContactScanner(
        cell.robot,
        cell.lasers,
        cell.probe,
        config=ScanConfig(speed_m_s=speed, ut_spacing_m=ut_spacing),
    )
    return Run(cell, doc, scanner.run(plan), truth)


def run_scan(
    scene: str,
    station: int,
    *,
    center: list[float],
    size: tuple[float, float],
    spacing: float,
    step: float = 0.005,
    speed: float = 0.03,
    faults: Faults | None = None,
    up: list[float] | None = None,
    ut_spacing: float = 0.003,
) -> Run:
    """Scan a ground-truth raster (test fixture: planned on the true surface)."""
    cell = build_cell(scene, station, faults=faults)
    doc = truth_raster_plan(
        cell, center_part=center, size_m=size, spacing_m=spacing, step_m=step, up_part=up
    )
    return run_plan(scene, station, doc, speed=speed, ut_spacing=ut_spacing, cell=cell)


def scan_rows(run: Run) -> np.ndarray:
    tel = run.result.recorder.telemetry()
    return np.asarray(tel["stage"] == 3)


def truth_contact(run: Run) -> np.ndarray:
    """True contact (N,) per telemetry row."""
    n = len(run.result.recorder)
    return np.asarray(run.truth.in_contact[-n:], dtype=bool)


def truth_force(run: Run) -> np.ndarray:
    """True normal force (N,) [N] per telemetry row."""
    n = len(run.result.recorder)
    return np.asarray(run.truth.normal_force_n[-n:], dtype=np.float64)
