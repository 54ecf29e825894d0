"""Shared scan runs (module-scoped: a closed-loop run costs seconds)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from backend.control import ContactScanner, ScanConfig, ScanResult, plan_from_dict
from sim.cell import ContactTruth, Faults, SimCell, build_cell, truth_raster_plan


@dataclass
class Run:
    cell: SimCell
    plan_doc: dict[str, Any]
    result: ScanResult
    truth: list[ContactTruth]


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
    plan = plan_from_dict(doc)
    cell.reset_robot(plan.approach[0])
    truth: list[ContactTruth] = []
    scanner = ContactScanner(
        cell.robot,
        cell.lasers,
        cell.probe,
        config=ScanConfig(speed_m_s=speed, ut_spacing_m=ut_spacing),
        on_state=lambda s, f: truth.append(cell.contact()),
    )
    return Run(cell, doc, scanner.run(plan), truth)


def scan_rows(run: Run) -> np.ndarray:
    tel = run.result.recorder.telemetry()
    return np.asarray(tel["stage"] == 3)
