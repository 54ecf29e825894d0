"""QR codes: corner accuracy of the decoders against the fitted corners, and code poses by
PnP (IPPE-square, the baseline) against the depth-plane method, on exact ground truth.

``.venv/bin/python -m bench.markers [--cases N] [--seed S] [--out FILE]``

1. **Corners** (thesis Fig. 5.4's experiment): N codes under random homographies
   (``sim.marker_images.code_under_homography``: 90–260 px, perspective, blur, noise);
   the worst corner's error [px] of the decoders' own corners (zxing-cpp, else OpenCV) and
   of ``backend.perception.decode_markers``' fitted ones, and the decode rate and time.
2. **Poses** at 0.5 m (``code_plane_view``: a 0.16 m code tilted up to 25°, corner noise
   σ 0.15 px — what the fitted corners give —, depth noise σ 0.8 mm, depth-scale bias
   0.5 %): position [mm] and rotation [mrad] error of ``pose_pnp`` and ``pose_plane``.
3. **Simulated captures**: every code fully in view of the built-in hull and plate
   stations, corner error of the fitted corners against the projected true corners.

Prints a table with the ratios and writes ``bench/results/markers.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from backend.perception import decode_markers  # noqa: E402
from backend.stitching import pose_plane, pose_pnp  # noqa: E402
from sim.marker_images import code_plane_view, code_under_homography  # noqa: E402

K_D415 = np.array([[910.0, 0.0, 640.0], [0.0, 910.0, 360.0], [0.0, 0.0, 1.0]])
SIZE_M = 0.16
STATIONS = (("hull_section", 0), ("hull_section", 1), ("hull_section", 2), ("cfrp_plate", 0))


def _pct(values: list[float]) -> dict[str, float]:
    a = np.asarray(values, dtype=np.float64)
    if a.size == 0:
        return {}
    return {k: round(float(np.percentile(a, q)), 4) for k, q in (("p50", 50), ("p95", 95))} | {
        "max": round(float(a.max()), 4)
    }


def corners(n: int, seed: int) -> dict[str, Any]:
    """Worst-corner errors [px] of the decoders' corners and of the fitted ones."""
    rng = np.random.default_rng(seed)
    raw, fitted, missed, wall = [], [], 0, 0.0
    for _ in range(n):
        shot = code_under_homography(rng, f"hullscan:bench:{rng.integers(0, 10**6)}")
        t = time.perf_counter()
        found = [m for m in decode_markers(shot.image) if m.payload == shot.payload]
        wall += time.perf_counter() - t
        if not found:
            missed += 1
            continue
        plain = [m for m in decode_markers(shot.image, refine=False) if m.payload == shot.payload]
        fitted.append(float(np.linalg.norm(found[0].corners_px - shot.corners_px, axis=1).max()))
        raw.append(float(np.linalg.norm(plain[0].corners_px - shot.corners_px, axis=1).max()))
    return {
        "cases": n,
        "missed": missed,
        "decode_s_mean": round(wall / n, 4),
        "decoder_px": _pct(raw),
        "fitted_px": _pct(fitted),
        "ratio_p50": round(float(np.median(raw) / np.median(fitted)), 1) if fitted else None,
    }


def _pose_error(T_est: np.ndarray, T: np.ndarray) -> tuple[float, float]:
    dR = T_est[:3, :3] @ T[:3, :3].T
    angle = float(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))
    return float(np.linalg.norm(T_est[:3, 3] - T[:3, 3]) * 1e3), angle * 1e3


def poses(n: int, seed: int) -> dict[str, Any]:
    """Position [mm] / rotation [mrad] errors of the two pose methods at 0.5 m."""
    rng = np.random.default_rng(seed)
    err: dict[str, list[tuple[float, float]]] = {"pnp": [], "plane": []}
    for _ in range(n):
        view = code_plane_view(rng, K_D415, SIZE_M)
        err["pnp"].append(
            _pose_error(
                pose_pnp(view.corners_px, K_D415, SIZE_M).T_camera_marker, view.T_camera_marker
            )
        )
        plane = pose_plane(view.corners_px, view.depth_m, K_D415, SIZE_M)
        err["plane"].append(_pose_error(plane.T_camera_marker, view.T_camera_marker))
    out: dict[str, Any] = {"cases": n}
    for name, rows in err.items():
        a = np.asarray(rows)
        out[name] = {"mm": _pct(list(a[:, 0])), "mrad": _pct(list(a[:, 1]))}
    out["rotation_ratio_p50"] = round(out["pnp"]["mrad"]["p50"] / out["plane"]["mrad"]["p50"], 1)
    return out


def simulated() -> list[dict[str, Any]]:
    """Fitted-corner errors [px] on the built-in stations' default captures."""
    from sim.capture import capture_station
    from sim.scene import load_scene
    from sim.world import World

    rows = []
    for scene, station in STATIONS:
        cap = capture_station(World(load_scene(scene)), station)
        H, W = cap.depth_m.shape
        T_camera_base = np.linalg.inv(cap.T_base_camera)
        found = {m.payload: m for m in decode_markers(cap.rgb)}
        for m in cap.markers_base:
            p = m.corners_cell @ T_camera_base[:3, :3].T + T_camera_base[:3, 3]
            uv = p @ cap.K.T
            uv = uv[:, :2] / uv[:, 2:]
            if not (np.all(p[:, 2] > 0) and np.all((uv > 2) & (uv < [W - 3, H - 3]))):
                continue
            side = float(np.linalg.norm(np.roll(uv, -1, axis=0) - uv, axis=1).min())
            hit = found.get(m.payload)
            rows.append(
                {
                    "station": f"{scene}/st{station}",
                    "payload": m.payload,
                    "side_px": round(side, 1),
                    "decoded": hit is not None,
                    "max_corner_px": None
                    if hit is None
                    else round(float(np.linalg.norm(hit.corners_px - uv, axis=1).max()), 3),
                }
            )
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "markers.json")
    a = ap.parse_args(argv)
    res = {"corners": corners(a.cases, a.seed), "poses": poses(a.cases, a.seed)}
    res["simulated"] = simulated()
    c, p = res["corners"], res["poses"]
    print(
        f"corners, {c['cases']} random homographies: {c['missed']} missed, {c['decode_s_mean']} s each"
    )
    print(f"  decoders' worst corner [px] {c['decoder_px']}")
    print(f"  fitted worst corner    [px] {c['fitted_px']}   (p50 ratio {c['ratio_p50']}x)")
    print(f"poses at 0.5 m, {p['cases']} views (0.5 % depth-scale bias):")
    for name in ("pnp", "plane"):
        print(f"  {name:5s} position [mm] {p[name]['mm']}   rotation [mrad] {p[name]['mrad']}")
    print(f"  rotation p50: plane {p['rotation_ratio_p50']}x better than PnP")
    print("simulated captures (codes fully in view):")
    for row in res["simulated"]:
        print(
            f"  {row['station']:16s} {row['payload']:28s} side {row['side_px']:6.1f} px  "
            f"decoded {row['decoded']!s:5s} worst corner {row['max_corner_px']} px"
        )
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
