"""Print the NDT models' accuracy against ground truth: ``python -m tests.ndt.measure``.

Same set-ups as the tests (seeded), with the numbers the tests only bound.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy import ndimage

from backend.ndt import (
    contact_time,
    cscan_grid,
    front_wall,
    gate,
    probe_offset_m,
    smooth_map,
    tap_metrics,
    window_length_s,
)
from sim.ndt import SimTapTester, SimUltrasonicProbe, TapperParams, UtProbeConfig
from sim.ndt import contact_stiffness as model_stiffness
from sim.structure import CFRP, DefectKind, LocalStructure
from tests.ndt.structures import (
    FS_UT,
    HullPanel,
    RectDefect,
    first_echo_depth,
    flat_cfrp,
    line_scans,
)

FS_TAP = 500e3


def ut_line(frequency_hz: float) -> dict[str, float]:
    defects = [
        RectDefect(0.020, 0.035, -1.0, 1.0, 0.0020, DefectKind.delamination),
        RectDefect(0.055, 0.070, -1.0, 1.0, 0.0045, DefectKind.delamination),
    ]
    x = np.arange(0.0, 0.09, 0.001)
    structure = flat_cfrp(np.stack([x, np.zeros_like(x)], axis=1), defects)
    film, scans = line_scans(structure, 0.010, frequency_hz, np.random.default_rng(0))
    fw, depth = first_echo_depth(scans, CFRP.velocity_m_s)
    back = gate(scans, 4.2e-6, 5.3e-6, sample_rate_hz=FS_UT, trigger_s=fw.time_of_flight_s)
    d = structure.defect_kind != 0
    return {
        "back wall |err| max [mm]": 1e3 * float(np.max(np.abs(depth[~d] - 0.007))),
        "defect depth |err| max [mm]": 1e3
        * float(np.max(np.abs(depth[d] - structure.defect_depth_m[d]))),
        "back-wall amp under/away": float(np.max(back.amplitude[d]) / np.min(back.amplitude[~d])),
        "probe offset |err| max [um]": 1e6
        * float(np.max(np.abs(probe_offset_m(fw.time_of_flight_s, delay_path_m=0.010) - film))),
    }


def ut_cscan_iou(frequency_hz: float) -> float:
    defect = RectDefect(0.012, 0.042, 0.010, 0.030, 0.003, DefectKind.delamination)

    def query(p: np.ndarray) -> tuple[LocalStructure, np.ndarray]:
        film = 0.3e-3 + 0.2e-3 * np.sin(p[:, 0] / 0.011) * np.cos(p[:, 1] / 0.013)
        return flat_cfrp(p[:, :2], [defect]), film

    probe = SimUltrasonicProbe(
        lambda: np.eye(4),
        query,
        rng=np.random.default_rng(7),
        config=UtProbeConfig(frequency_hz=frequency_hz, duration_s=25e-6),
    )
    cell = 0.002
    X, Y = np.meshgrid(np.arange(cell / 2, 0.056, cell), np.arange(cell / 2, 0.040, cell))
    xy = np.stack([X.ravel(), Y.ravel()], axis=1)
    T = np.tile(np.eye(4), (xy.shape[0], 1, 1))
    T[:, :2, 3] = xy
    scans = probe.fire_at(T)
    fw = front_wall(scans, sample_rate_hz=FS_UT, search_end_s=20e-6)
    g = gate(scans, 0.8e-6, 4.2e-6, sample_rate_hz=FS_UT, trigger_s=fw.time_of_flight_s)
    grid = cscan_grid(xy, g.amplitude, cell, origin_m=[0.0, 0.0])
    found = grid.image >= 0.5 * np.nanmax(grid.image)
    xc, yc = grid.cell_centers()
    truth = defect.contains(np.stack(np.meshgrid(xc, yc), axis=-1))
    return float(np.sum(found & truth) / np.sum(found | truth))


def tap_panel(params: TapperParams, cell: float = 0.0125) -> dict[str, float]:
    panel = HullPanel()
    X, Y = np.meshgrid(np.arange(cell / 2, 0.6, cell), np.arange(cell / 2, 0.4, cell))
    xy = np.stack([X.ravel(), Y.ravel()], axis=1)
    T = np.tile(np.eye(4), (xy.shape[0], 1, 1))
    T[:, :2, 3] = xy
    tapper = SimTapTester(
        lambda: np.eye(4),
        lambda p: panel.structure_at(p[:, :2]),
        rng=np.random.default_rng(11),
        params=params,
    )
    sig = tapper.tap_at(T)
    tau = contact_time(sig.force_n, sample_rate_hz=FS_TAP)
    out = {
        "tau median [ms]": 1e3 * float(np.median(tau)),
        "tau |meas/model-1| max [%]": 100 * float(np.max(np.abs(tau / sig.contact_time_s - 1))),
    }

    def grid(v: np.ndarray) -> np.ndarray:
        return cscan_grid(xy, v, cell, origin_m=[0, 0]).image

    defects = [grid(d.contains(xy).astype(float)) > 0.5 for d in panel.defects]
    near = ndimage.binary_dilation(np.any(defects, axis=0), iterations=2)
    bays = grid((panel.structure_at(xy).stiffener == 0).astype(float)) > 0.5
    for which in ("half", "full"):
        window = window_length_s(tau, "half") * (1.0 if which == "half" else 2.0)
        m = tap_metrics(sig.force_n, sig.sound, sample_rate_hz=FS_TAP, window_s=window)
        for name in ("q", "energy", "trace_energy", "contact_time_s"):
            img = smooth_map(grid(getattr(m, name)), cell_m=cell)
            top = img >= np.nanquantile(img, 0.9)
            cover = [float(np.mean(top[d])) for d in defects]
            out[f"{which} {name}: top10% near defects"] = float(np.mean(near[top]))
            out[f"{which} {name}: defect cover"] = min(cover)
            out[f"{which} {name}: false pos in bays"] = (
                float(np.mean(bays[top & ~near])) if np.any(top & ~near) else float("nan")
            )
    return out


def main() -> None:
    for f in (5e6, 10e6):
        for k, v in ut_line(f).items():
            print(f"UT {f / 1e6:.0f} MHz  {k:32s} {v:.4f}")
        print(f"UT {f / 1e6:.0f} MHz  {'C-scan -6 dB IoU':32s} {ut_cscan_iou(f):.3f}")
    p = TapperParams()
    nominal = np.pi * np.sqrt(p.mass_kg / model_stiffness(flat_hull(), p))
    print(f"tap nominal hull tau (model) [ms] {1e3 * nominal[0]:.4f}")
    for label, params in (
        ("with conversion", p),
        ("no conversion", dataclasses.replace(p, conversion_max=p.conversion_min)),
    ):
        for k, v in tap_panel(params).items():
            print(f"tap {label:16s} {k:44s} {v:.3f}")


def flat_hull() -> LocalStructure:
    return HullPanel().structure_at(np.array([[0.2, 0.2]]))


if __name__ == "__main__":
    main()
