"""The planner's front end — cloud, locate + region, raster — against its previous code.

Times the three first stages of ``make_plan`` (``plan.timings_ms``: ``cloud``,
``locate_roi``, ``raster``) on simulated captures and checks that the present code gives
the same results as the code at :data:`REFERENCE` (the implementation before the
front end was made fast), which is read from git (``git show``) into private modules
and run side by side in the same process, interleaved repeat by repeat:

* cloud: ``cloud_from_capture`` — points to 1e-9 m; pixels, depths and the index
  image identical;
* locate + region: the ROI mask, ``locate_large`` and their intersection, as
  ``make_plan`` does it — labels, part mask and region identical;
* raster: ``raster_path`` of that region (rows, 20 mm spacing, 10 mm step) — same
  lines, segments and flags; points, normals and tool poses to 1e-9, waypoint pixels
  to 1e-6 px.

Cases: ``hull_section`` stations 0-2 and every other built-in scene's station 0, each
captured at 1.0 m; regions: the 1.0 × 0.5 m rectangle at the image centre (at the
median depth, as ``bench/planning.py``) and the near-whole image [63, 35]-[1215, 683].
The benchmark region of issue 10 is ``hull_section`` station 0, the rectangle.

Run: ``.venv/bin/python -m bench.raster [--repeats 5] [--directions rows,cols]``
(prints a table, writes ``bench/results/raster.json``). Wall times are medians of the
repeats; the machine is shared, so compare the ratios, which come from the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from backend.perception import Capture, Roi, load_capture, rectangle  # noqa: E402  # noqa: E402
from backend.perception import cloud as new_cloud  # noqa: E402
from backend.perception import locate as new_locate  # noqa: E402
from backend.planning import raster as new_raster  # noqa: E402

REFERENCE = "0ab3359"
"""Commit whose cloud, locate and raster modules are the baseline."""

RESULTS = ROOT / "bench" / "results" / "raster.json"
TOL_M = 1e-9
TOL_PX = 1e-6
NEAR_WHOLE = (63, 35, 1215, 683)


def _from_git(path: str, name: str, package: str) -> types.ModuleType:
    """The module at ``path`` as of :data:`REFERENCE`, imported as ``name`` with its
    relative imports resolved in ``package`` (errors, capture: unchanged)."""
    try:
        src = subprocess.run(
            ["git", "-C", str(ROOT), "show", f"{REFERENCE}:{path}"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    except (OSError, subprocess.CalledProcessError) as exc:
        raise SystemExit(
            f"bench.raster needs the git history for its baseline ({REFERENCE}:{path}): {exc}"
        ) from exc
    mod = types.ModuleType(name)
    mod.__package__ = package
    mod.__file__ = f"{REFERENCE}:{path}"
    sys.modules[name] = mod
    exec(compile(src, mod.__file__, "exec"), mod.__dict__)
    return mod


def reference() -> types.SimpleNamespace:
    """The baseline cloud, locate and raster modules; the raster uses the baseline
    normals and projection."""
    cloud = _from_git("backend/perception/cloud.py", "_reference_cloud", "backend.perception")
    locate = _from_git("backend/perception/locate.py", "_reference_locate", "backend.perception")
    raster = _from_git("backend/planning/raster.py", "_reference_raster", "backend.planning")
    raster.estimate_normals_at = cloud.estimate_normals_at
    raster.project_to_pixels = cloud.project_to_pixels
    return types.SimpleNamespace(cloud=cloud, locate=locate, raster=raster)


def present() -> types.SimpleNamespace:
    return types.SimpleNamespace(cloud=new_cloud, locate=new_locate, raster=new_raster)


def _capture(scene: str, station: int) -> Capture:
    from sim.capture import capture_station, write_capture

    cap = capture_station(scene, station, distance=1.0)
    d = Path(tempfile.mkdtemp(prefix="bench_raster_"))
    write_capture(cap, d)
    return load_capture(d)


def _rois(cap: Capture) -> dict[str, Roi]:
    W, H = cap.intrinsics.width, cap.intrinsics.height
    Z = float(np.median(cap.depth_m[cap.depth_m > 0]))
    f = cap.intrinsics.K[0, 0]
    w, h = 1.0 * f / Z, 0.5 * f / Z
    u0, v0 = max(0.0, W / 2 - w / 2), max(0.0, H / 2 - h / 2)
    u1, v1 = min(W - 1.0, W / 2 + w / 2), min(H - 1.0, H / 2 + h / 2)
    return {
        "rect 1.0x0.5 m": Roi((rectangle(u0, v0, u1, v1),)),
        "near whole": Roi((rectangle(*NEAR_WHOLE),)),
    }


def _stages(
    impl: types.SimpleNamespace, cap: Capture, roi: Roi, direction: str
) -> tuple[dict[str, float], dict[str, Any]]:
    """Run the three stages as ``make_plan`` does; wall times [ms] and outputs."""
    t0 = time.perf_counter()
    cloud = impl.cloud.cloud_from_capture(cap)
    t1 = time.perf_counter()
    region = roi.mask(cap.intrinsics.width, cap.intrinsics.height)
    if not region.any() or not cloud.in_mask(region).any():
        raise RuntimeError("the region has no depth data")
    part = impl.locate.locate_large(cloud)
    region = region & part.image_mask
    t2 = time.perf_counter()
    path = impl.raster.raster_path(cloud, region, direction=direction)
    t3 = time.perf_counter()
    ms = {"cloud": 1e3 * (t1 - t0), "locate_roi": 1e3 * (t2 - t1), "raster": 1e3 * (t3 - t2)}
    return ms, {"cloud": cloud, "part": part, "region": region, "raster": path}


def _max_diff(a: np.ndarray, b: np.ndarray) -> float:
    if a.shape != b.shape:
        return float("inf")
    return float(np.abs(a - b).max()) if a.size else 0.0


def compare(ref: dict[str, Any], new: dict[str, Any]) -> dict[str, Any]:
    """Differences between the two implementations' outputs, stage by stage."""
    a, b = ref["cloud"], new["cloud"]
    cloud_diff = _max_diff(a.points, b.points)
    cloud_same = (
        cloud_diff <= TOL_M
        and np.array_equal(a.pixels, b.pixels)
        and np.array_equal(a.depth, b.depth)
        and np.array_equal(a.index, b.index)
    )
    pa, pb = ref["part"], new["part"]
    locate_same = (
        np.array_equal(pa.labels, pb.labels)
        and np.array_equal(pa.mask, pb.mask)
        and np.array_equal(pa.image_mask, pb.image_mask)
        and np.array_equal(ref["region"], new["region"])
    )
    ra, rb = ref["raster"], new["raster"]
    structure = (
        len(ra) == len(rb)
        and np.array_equal(ra.line_keys, rb.line_keys)
        and np.array_equal(ra.segment, rb.segment)
        and np.array_equal(ra.line, rb.line)
        and np.array_equal(ra.interpolated, rb.interpolated)
    )
    raster_diff = (
        max(
            _max_diff(ra.points, rb.points),
            _max_diff(ra.normals, rb.normals),
            _max_diff(ra.T_base_tcp, rb.T_base_tcp),
        )
        if structure
        else float("inf")
    )
    pixel_diff = _max_diff(ra.pixels, rb.pixels) if structure else float("inf")
    return {
        "cloud_same": bool(cloud_same),
        "cloud_max_diff_m": cloud_diff,
        "locate_same": bool(locate_same),
        "raster_same": bool(structure and raster_diff <= TOL_M and pixel_diff <= TOL_PX),
        "raster_max_diff": raster_diff,
        "raster_max_pixel_diff": pixel_diff,
        "waypoints": len(rb),
        "lines": int(rb.line_keys.size),
    }


def _median(x: list[float]) -> float:
    return float(np.median(x))


def run_case(
    ref: types.SimpleNamespace,
    cap: Capture,
    roi: Roi,
    direction: str,
    repeats: int,
) -> dict[str, Any]:
    """Time both implementations, interleaved, and compare their outputs."""
    impls: dict[str, types.SimpleNamespace] = {"reference": ref, "present": present()}
    times: dict[str, dict[str, list[float]]] = {k: {} for k in impls}
    outputs: dict[str, dict[str, Any]] = {}
    for rep in range(repeats + 1):  # the first round warms up (imports, caches)
        for name, impl in impls.items() if rep % 2 == 0 else reversed(impls.items()):
            ms, outputs[name] = _stages(impl, cap, roi, direction)
            if rep == 0:
                continue
            for k, v in ms.items():
                times[name].setdefault(k, []).append(v)
    out: dict[str, Any] = {"check": compare(outputs["reference"], outputs["present"])}
    for name in impls:
        med = {k: _median(v) for k, v in times[name].items()}
        med["front_end"] = sum(med.values())
        out[name + "_ms"] = med
    out["ratio"] = {
        k: out["reference_ms"][k] / max(out["present_ms"][k], 1e-9) for k in out["present_ms"]
    }
    return out


def cases() -> list[tuple[str, int]]:
    from sim.scene import list_builtin_scenes

    rest = [s for s in list_builtin_scenes() if s != "hull_section"]
    return [("hull_section", 0), ("hull_section", 1), ("hull_section", 2)] + [(s, 0) for s in rest]


def run(
    repeats: int = 5,
    directions: tuple[str, ...] = ("rows",),
    only: Callable[[str, int], bool] | None = None,
) -> dict[str, Any]:
    ref = reference()
    res: dict[str, Any] = {
        "reference_commit": REFERENCE,
        "repeats": repeats,
        "cpus": os.cpu_count(),
        "load_average_start": list(os.getloadavg()),
        "cases": [],
    }
    for scene, station in cases():
        if only is not None and not only(scene, station):
            continue
        cap = _capture(scene, station)
        for roi_name, roi in _rois(cap).items():
            for direction in directions:
                r = run_case(ref, cap, roi, direction, repeats)
                r.update(scene=scene, station=station, roi=roi_name, direction=direction)
                res["cases"].append(r)
                _print_row(r)
    res["load_average_end"] = list(os.getloadavg())
    bench = [
        c
        for c in res["cases"]
        if c["scene"] == "hull_section"
        and c["station"] == 0
        and c["roi"].startswith("rect")
        and c["direction"] == "rows"
    ]
    if bench:
        res["benchmark_region"] = {
            "case": "hull_section station 0, rect 1.0x0.5 m, rows",
            "reference_ms": bench[0]["reference_ms"],
            "present_ms": bench[0]["present_ms"],
            "ratio": bench[0]["ratio"],
            "goal_front_end_ms": 250.0,
        }
    res["all_same"] = all(
        c["check"]["cloud_same"] and c["check"]["locate_same"] and c["check"]["raster_same"]
        for c in res["cases"]
    )
    return res


_HEADER = (
    f"{'case':<30} {'roi':<15} {'dir':<4} "
    + " ".join(f"{k:>22}" for k in ("cloud", "locate+roi", "raster", "front end"))
    + "  same"
)


def _print_row(r: dict[str, Any]) -> None:
    if not getattr(_print_row, "header", False):
        print("stage wall time [ms]: reference -> present (ratio)")
        print(_HEADER)
        _print_row.header = True  # type: ignore[attr-defined]
    cells = []
    for k in ("cloud", "locate_roi", "raster", "front_end"):
        a, b = r["reference_ms"][k], r["present_ms"][k]
        cells.append(f"{a:7.1f} -> {b:6.1f} ({a / b:4.1f}x)")
    c = r["check"]
    same = "yes" if c["cloud_same"] and c["locate_same"] and c["raster_same"] else "NO"
    case = f"{r['scene']} st{r['station']} ({c['waypoints']} wp)"
    print(
        f"{case:<30} {r['roi']:<15} {r['direction']:<4} "
        + " ".join(f"{x:>22}" for x in cells)
        + f"  {same}",
        flush=True,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=5, help="timed repeats per case")
    ap.add_argument("--directions", default="rows", help="raster directions, e.g. rows,cols")
    ap.add_argument("--scene", default=None, help="only this scene")
    args = ap.parse_args()
    only = None if args.scene is None else (lambda s, k: s == args.scene)
    res = run(args.repeats, tuple(args.directions.split(",")), only)
    b = res.get("benchmark_region")
    if b:
        print(
            f"benchmark region ({b['case']}): front end {b['reference_ms']['front_end']:.0f} -> "
            f"{b['present_ms']['front_end']:.0f} ms ({b['ratio']['front_end']:.1f}x; goal <= "
            f"{b['goal_front_end_ms']:.0f} ms)"
        )
    print("all outputs the same:", res["all_same"])
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(res, indent=2))
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
