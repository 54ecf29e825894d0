"""Tap scans of hull_section's back-drilled squares, through the real planner and the MuJoCo cell.

Each 100 × 100 mm square (back-drilled to 2 mm and to 5 mm) is tapped from the station
nearest it: a capture looking at it, an operator region of about 0.2 × 0.2 m of surface
around it, ``make_plan(..., tool="tap_tester", spacing_m=0.05, step_m=0.02)``, the tap
executor on the physics cell (starting at the capture configuration), the maps and the
indications. Against the scene's ground truth (the square's patch): which metrics flag the
square, where, how large, and what they flag elsewhere.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from backend.control import PlanFormatError, check_tap_grid, tap_plan_from_dict
from backend.core.transforms import transform_points
from bench.station_plan import plan_station_roi
from sim.cell import build_cell
from sim.scene import load_scene
from sim.tap_run import run_tap_scan

SCENE = "hull_section"
REGION_M = (0.2, 0.2)

pytestmark = pytest.mark.slow  # two captures, plans and tap scans: about 100 s on 2 cores


def _nearest_station(k: int) -> tuple[int, np.ndarray]:
    """The station nearest defect ``k`` and the defect's centre in its base frame."""
    scene = load_scene(SCENE)
    cell = build_cell(SCENE, 0)
    c_part = cell.world.part.defects[k].patch.T_part_patch[:3, 3]
    bases = [np.asarray(st.pose.matrix())[:3, 3] for st in scene.stations]
    i = int(np.argmin([np.linalg.norm(b - c_part) for b in bases]))
    T_base_part = np.linalg.inv(np.asarray(scene.stations[i].pose.matrix()))
    return i, transform_points(T_base_part, c_part[None])[0]


@pytest.fixture(scope="module")
def plan_2mm() -> tuple[int, dict[str, Any]]:
    station, c_base = _nearest_station(0)
    planned = plan_station_roi(
        SCENE, station, REGION_M, look_at=c_base, tool="tap_tester", spacing_m=0.05, step_m=0.02
    )
    return station, planned.plan


@pytest.fixture(scope="module", params=[0, 1], ids=["drilled2mm", "drilled5mm"])
def tapped(
    request: pytest.FixtureRequest,
    plan_2mm: tuple[int, dict[str, Any]],
    tmp_path_factory: pytest.TempPathFactory,
) -> Any:
    k = int(request.param)
    station, c_base = _nearest_station(k)
    if k == 0:
        doc = plan_2mm[1]
    else:
        doc = plan_station_roi(
            SCENE,
            station,
            REGION_M,
            look_at=c_base,
            tool="tap_tester",
            spacing_m=0.05,
            step_m=0.02,
        ).plan
    out = tmp_path_factory.mktemp(f"tap{k}")
    steps: list[tuple[int, str]] = []
    run = run_tap_scan(SCENE, station, doc, out, on_progress=lambda i, n, s: steps.append((i, s)))
    return k, run, out, steps


def test_every_tap_point_is_tapped_with_force_and_sound(tapped: Any) -> None:
    k, run, out, steps = tapped
    r = run.result
    print(
        f"defect {k}: {len(r.taps)} taps, sim {r.sim_time_s:.1f} s, {r.time_per_tap_s:.3f} s per "
        f"tap, wall {r.wall_time_s:.1f} s, hold force median {np.median(r.hold_force_n):.1f} N"
    )
    assert r.completed and r.reached.all() and len(r.taps) == len(r.plan)
    assert r.time_per_tap_s <= 0.53  # measured 0.46 (2 mm) and 0.52 (5 mm) s
    assert np.all(np.abs(r.hold_force_n - 20.0) < 3.5)  # within the settle tolerance
    assert run.summary["sample_rate_hz"] >= 48e3
    # each tap is made at its waypoint: the tcp within 2 mm of it, the tool along the normal
    p = np.stack([t.T_base_tcp[:3, 3] for t in r.taps])
    assert np.max(np.linalg.norm(p - r.plan.points_base[r.waypoint], axis=1)) < 0.002
    z = np.stack([t.T_base_tcp[:3, 2] for t in r.taps])
    n_true = run.cell.true_normals_base(p)
    assert np.degrees(np.arccos(np.min(np.sum(-z * n_true, axis=1)))) < 3.0
    assert [s for _, s in steps].count("tap") == len(r.taps)
    d = np.load(out / "taps.npz")
    for key in ("p", "tau_s", "k", "E", "E_eps", "q", "q_smoothed", "indication"):
        assert d[key].shape[0] == len(r.taps), key
    doc = json.loads((out / "indications.json").read_text())
    assert {"p", "size_m", "area_m2", "metric"} <= set(doc["indications"][0])
    assert (out / "tap_q.png").exists() and (out / "tap_tau.png").exists()


def test_which_metrics_flag_the_square(tapped: Any) -> None:
    k, run, _, _ = tapped
    maps = run.maps
    cell = run.cell
    d = cell.world.part.defects[k]
    c = transform_points(cell.T_base_part, d.patch.T_part_patch[:3, 3][None])[0]
    inside = d.patch.contains(cell.to_part(maps.p))
    assert inside.sum() >= 6  # the grid holds the square
    for name in maps.z:
        z = maps.z[name]
        print(
            f"defect {k} {name:6s}: z over the square median {np.median(z[inside]):7.2f}, "
            f"elsewhere max {np.max(z[~inside]):7.2f}"
        )
    by_metric: dict[str, list[Any]] = {}
    for ind in maps.indications:
        by_metric.setdefault(ind.metric, []).append(ind)
        print(
            f"  {ind.metric}: centre {1e3 * np.linalg.norm(ind.p - c):.1f} mm off, size "
            f"{np.round(np.asarray(ind.size_m) * 1e3)} mm, area {ind.area_m2 * 1e4:.0f} cm², "
            f"{inside[ind.taps].mean():.2f} of its taps over the square"
        )
    # measured: 2 mm: τ and k (the same channel); 5 mm: τ, k and q in the full-period window
    assert set(by_metric) == ({"tau", "k"} if k == 0 else {"tau", "k", "q_full"})
    true_size = 2.0 * np.asarray(d.patch.half_extents_m)
    true_area = float(np.prod(true_size))
    for name, inds in by_metric.items():
        (ind,) = inds  # one region per metric: no false call elsewhere
        assert np.linalg.norm(ind.p - c) < 0.017  # measured ≤ 15.6 mm (q_full), τ ≤ 12.8 mm
        # sizes measured 86–111 mm; the pair is unordered against the patch's own axes
        assert np.all(np.abs(np.sort(ind.size_m) - np.sort(true_size)) < 0.016)
        if name != "q_full":
            assert inside[ind.taps].sum() == inside.sum()  # every tap over the square
            assert ind.area_m2 == pytest.approx(true_area, rel=0.25)  # measured 0.79, 0.94
    # in this model q (half period) and E do not reach the threshold over the square
    assert "q" not in by_metric and "E" not in by_metric


def _doc_2mm(plan_2mm: tuple[int, dict[str, Any]]) -> dict[str, Any]:
    return copy.deepcopy(plan_2mm[1])


def test_a_plan_for_the_ut_probe_is_refused(
    plan_2mm: tuple[int, dict[str, Any]], tmp_path: Path
) -> None:
    doc = _doc_2mm(plan_2mm)
    doc["options"]["tool"] = "cw_probe"
    with pytest.raises(PlanFormatError, match="made for the tool 'cw_probe', not the tap tester"):
        run_tap_scan(SCENE, plan_2mm[0], doc, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_a_grid_finer_than_the_tapper_is_refused(
    plan_2mm: tuple[int, dict[str, Any]], tmp_path: Path
) -> None:
    doc = _doc_2mm(plan_2mm)
    doc["options"]["step_m"] = 0.008
    with pytest.raises(PlanFormatError, match=r"step_m 8\.0 mm is finer than the tapper footprint"):
        run_tap_scan(SCENE, plan_2mm[0], doc, tmp_path / "out")
    assert not (tmp_path / "out").exists()
    with pytest.raises(PlanFormatError, match=r"spacing_m 10\.0 mm"):
        check_tap_grid(0.010, 0.02)
    check_tap_grid(0.012, 0.012)  # the footprint itself is allowed
    del doc["options"]["tool"]
    with pytest.raises(PlanFormatError, match=r"options\.tool"):
        tap_plan_from_dict(doc)
