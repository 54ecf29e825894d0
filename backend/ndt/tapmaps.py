"""Tap-scan maps and indications (SPEC §5.11, thesis ch. 6, Eqs. 6.1–6.9).

From the taps of a scan (force and sound per tap point) per tap: contact time τ (Eq. 6.1),
the stiffness k = m(π/τ)² (as CATT-style testers image), E (Eq. 6.2), E_ε (Eq. 6.8) and q
(Eq. 6.9) in the half- and full-period windows (:mod:`.tapfusion`). The taps are laid on a
2D frame of the surface (u along the tap lines, v across, from the taps' own geometry),
binned on a ``cell_m`` grid and smoothed over ``window_m`` × ``window_m`` in log10
(:func:`~backend.ndt.tapfusion.smooth_map`); each tap reads its smoothed value back.

Decision rule (one per metric, :data:`METRIC_SIGN` says which way is a defect): robust
z-score of the smoothed log value against the region's median,
z = sign·(x − median)/(1.4826·MAD); a tap is flagged when z ≥ ``z_threshold``; flagged
taps closer than ``link_factor`` × the diagonal of the tap pitch are one region; regions
of fewer than ``min_taps`` taps are dropped. A region is measured on its core, the taps
with z ≥ ``core_fraction`` × its peak z (half maximum): its size is the core's extent along
u and v plus one pitch each (each tap stands for a pitch × pitch cell), its area the core's
tap count × the pitch cell, its centre the mean of the core's points (base frame, on the
surface to within the sagitta over the region).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .colormap import colormap
from .cscan import cscan_grid
from .errors import NdtError
from .tapfusion import contact_time, smooth_map, tap_metrics, window_length_s

METRIC_SIGN: dict[str, float] = {
    "q": 1.0,
    "q_full": 1.0,
    "tau": 1.0,
    "k": -1.0,
    "E": 1.0,
    "E_eps": 1.0,
}
"""Which way each smoothed log metric moves over a defect: softer (longer τ, lower k),
louder (E), more modal conversion (q). E_ε is a structure map; + is its louder side."""


@dataclass(frozen=True)
class TapMapConfig:
    """Map and decision-rule parameters.

    Attributes:
        tapper_mass_kg: Tapper mass m of the stiffness channel k = m(π/τ)² [kg].
        cell_m: Map cell edge [m].
        window_m: Smoothing window edge [m] (thesis: 50 mm).
        z_threshold: Robust z-score at or above which a tap is flagged [1].
        min_taps: Smallest region kept [taps].
        core_fraction: A region's centre, size and area are those of its taps at or above
            this fraction of its peak z (the smoothing window spreads a defect's excess
            over its neighbours; the half-maximum core undoes most of that) [1].
        link_factor: Flagged taps within this × the pitch diagonal are connected [1].
        metrics: Metrics that make indications (keys of :data:`METRIC_SIGN`); the first
            one's flags are ``indication`` in ``taps.npz``.
    """

    tapper_mass_kg: float = 0.0136
    cell_m: float = 0.01
    window_m: float = 0.05
    z_threshold: float = 3.5
    min_taps: int = 2
    core_fraction: float = 0.5
    link_factor: float = 1.1
    metrics: tuple[str, ...] = ("q", "tau", "k", "E", "E_eps", "q_full")


@dataclass(frozen=True)
class TapIndication:
    """A connected region of flagged taps.

    Attributes:
        p: (3,) centre (base frame) [m].
        size_m: (a, b) extent along the tap lines and across them [m].
        area_m2: Area [m²].
        metric: The metric that flagged it.
        taps: (M,) indices of its taps.
        peak_z: Largest robust z-score in it [1].
        core: (C,) its taps at or above ``core_fraction`` × ``peak_z``: the centre, size
            and area are theirs.
    """

    p: NDArray[np.float64]
    size_m: tuple[float, float]
    area_m2: float
    metric: str
    taps: NDArray[np.int64]
    peak_z: float
    core: NDArray[np.int64]

    def to_dict(self) -> dict[str, Any]:
        """The ``indications.json`` entry."""
        return {
            "p": [float(x) for x in self.p],
            "size_m": [float(self.size_m[0]), float(self.size_m[1])],
            "area_m2": float(self.area_m2),
            "metric": self.metric,
            "n_taps": int(self.taps.size),
            "n_core_taps": int(self.core.size),
            "peak_z": float(self.peak_z),
        }


@dataclass(frozen=True)
class TapMaps:
    """Per-tap metrics, their smoothed maps and the indications.

    Attributes:
        p: (N, 3) tap points (base frame) [m].
        uv: (N, 2) tap points in the surface frame [m].
        values: Per-tap raw values (N,) by metric name (``tau_s`` as ``tau``).
        smoothed: Per-tap smoothed log10 values (N,) by metric name.
        z: Per-tap robust z-scores (N,) by metric name.
        grids: Smoothed (H, W) log10 maps by metric name (row ↔ v, column ↔ u).
        origin_m: (2,) lower corner of the grids in (u, v) [m].
        pitch_m: (along, across) tap pitch [m].
        windows_s: (half, full) analysis windows [s].
        indications: Every region of every metric in :attr:`TapMapConfig.metrics`.
        config: The parameters used.
    """

    p: NDArray[np.float64]
    uv: NDArray[np.float64]
    values: dict[str, NDArray[np.float64]]
    smoothed: dict[str, NDArray[np.float64]]
    z: dict[str, NDArray[np.float64]]
    grids: dict[str, NDArray[np.float64]]
    origin_m: NDArray[np.float64]
    pitch_m: tuple[float, float]
    windows_s: tuple[float, float]
    indications: tuple[TapIndication, ...]
    config: TapMapConfig

    def flagged(self, metric: str) -> NDArray[np.bool_]:
        """(N,) True for the taps in a kept region of ``metric``."""
        out = np.zeros(self.p.shape[0], dtype=bool)
        for ind in self.indications:
            if ind.metric == metric:
                out[ind.taps] = True
        return out


def surface_frame(
    p: NDArray[np.float64], n: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], tuple[float, float]]:
    """A 2D frame of the tapped surface: (uv (N, 2) [m], R (3, 3) columns u, v, n, pitch).

    u is the mean direction of the short steps between consecutive taps (along the tap
    lines), v = n × u with n the mean outward normal.
    """
    nm = n.mean(axis=0)
    nm /= np.linalg.norm(nm)
    d = np.diff(p, axis=0)
    length = np.linalg.norm(d, axis=1)
    if length.size == 0:
        u = np.cross(nm, [0.0, 0.0, 1.0])
        along = 0.0
    else:
        along = float(np.median(length))
        short = d[(length > 0) & (length < 1.5 * along)]
        ref = short[0] if len(short) else d[0]
        u = np.sum(np.where((short @ ref >= 0)[:, None], short, -short), axis=0)
    u = u - np.dot(u, nm) * nm
    if np.linalg.norm(u) < 1e-9:
        u = np.cross(nm, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(nm, u)
    R = np.column_stack([u, v, nm])
    uv = (p - p.mean(axis=0)) @ R[:, :2]
    across = 0.0
    if uv.shape[0] > 1:
        dv = np.abs(uv[:, None, 1] - uv[None, :, 1])
        du = np.abs(uv[:, None, 0] - uv[None, :, 0])
        cand = np.where((dv > 0.5 * max(along, 1e-3)) & (du < 0.5 * max(along, 1e-3)), dv, np.inf)
        nearest = cand.min(axis=1)
        nearest = nearest[np.isfinite(nearest)]
        across = float(np.median(nearest)) if nearest.size else along
    return uv, R, (along, across or along)


def robust_z(x: ArrayLike, sign: float = 1.0) -> NDArray[np.float64]:
    """sign·(x − median)/(1.4826·MAD) over the finite values; NaN stays NaN."""
    a = np.asarray(x, dtype=np.float64)
    f = a[np.isfinite(a)]
    if f.size == 0:
        return np.full(a.shape, np.nan)
    med = float(np.median(f))
    mad = 1.4826 * float(np.median(np.abs(f - med)))
    scale = mad if mad > 1e-12 else max(float(np.std(f)), 1e-12)
    return np.asarray(sign * (a - med) / scale, dtype=np.float64)


def _components(uv: NDArray[np.float64], idx: NDArray[np.int64], radius: float) -> list[Any]:
    """Connected groups of the taps ``idx`` (neighbours within ``radius`` in uv)."""
    parent = list(range(idx.size))

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    pts = uv[idx]
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    for a, b in zip(*np.nonzero(np.triu(d <= radius, 1)), strict=True):
        parent[find(int(a))] = find(int(b))
    groups: dict[int, list[int]] = {}
    for a in range(idx.size):
        groups.setdefault(find(a), []).append(int(idx[a]))
    return [np.asarray(g, dtype=np.int64) for g in groups.values()]


def tap_maps(
    p_base: ArrayLike,
    normals_base: ArrayLike,
    force_n: ArrayLike,
    sound: ArrayLike,
    *,
    sample_rate_hz: float,
    config: TapMapConfig | None = None,
) -> TapMaps:
    """Metrics, smoothed maps and indications of a tap scan.

    Args:
        p_base: (N, 3) tap points on the surface (base frame) [m].
        normals_base: (N, 3) outward surface normals there.
        force_n: (N, S) force histories [N] from first contact.
        sound: (N, S) microphone histories [Pa].
        sample_rate_hz: Sampling rate [Hz].
        config: Parameters.

    Raises:
        NdtError: Fewer than 2 taps, bad shapes or an unknown metric.
    """
    cfg = config or TapMapConfig()
    p = np.asarray(p_base, dtype=np.float64).reshape(-1, 3)
    n = np.asarray(normals_base, dtype=np.float64).reshape(-1, 3)
    if p.shape[0] < 2 or n.shape != p.shape:
        raise NdtError(
            f"need at least 2 taps with one normal each, got {p.shape[0]} points and "
            f"{n.shape[0]} normals",
            field="p",
        )
    unknown = [m for m in cfg.metrics if m not in METRIC_SIGN]
    if unknown:
        raise NdtError(
            f"unknown metric(s) {unknown}; known: {sorted(METRIC_SIGN)}", field="metrics"
        )
    tau0 = contact_time(force_n, sample_rate_hz=sample_rate_hz)
    half = window_length_s(tau0, "half")
    full = window_length_s(tau0, "full")
    mh = tap_metrics(force_n, sound, sample_rate_hz=sample_rate_hz, window_s=half)
    mf = tap_metrics(force_n, sound, sample_rate_hz=sample_rate_hz, window_s=full)
    tau = mh.contact_time_s
    with np.errstate(divide="ignore", invalid="ignore"):
        k = cfg.tapper_mass_kg * (np.pi / tau) ** 2
    values = {
        "tau": tau,
        "k": k,
        "E": mh.energy,
        "E_eps": mh.trace_energy,
        "q": mh.q,
        "q_full": mf.q,
    }
    uv, _, pitch = surface_frame(p, n)
    origin = uv.min(axis=0) - 0.5 * cfg.cell_m
    cell_ij = np.floor((uv - origin) / cfg.cell_m + 1e-9).astype(np.int64)
    smoothed: dict[str, NDArray[np.float64]] = {}
    grids: dict[str, NDArray[np.float64]] = {}
    z: dict[str, NDArray[np.float64]] = {}
    for name, val in values.items():
        g = cscan_grid(uv, val, cfg.cell_m, origin_m=origin)
        img = smooth_map(g.image, cell_m=cfg.cell_m, window_m=cfg.window_m, log=True)
        grids[name] = img
        smoothed[name] = img[cell_ij[:, 1], cell_ij[:, 0]]
        z[name] = robust_z(smoothed[name], METRIC_SIGN[name])
    radius = cfg.link_factor * float(np.hypot(*pitch))
    cell_area = pitch[0] * pitch[1]
    found: list[TapIndication] = []
    for name in cfg.metrics:
        hit = np.nonzero(np.nan_to_num(z[name], nan=-np.inf) >= cfg.z_threshold)[0]
        for grp in _components(uv, hit.astype(np.int64), radius) if hit.size else []:
            if grp.size < cfg.min_taps:
                continue
            peak = float(np.max(z[name][grp]))
            core = grp[z[name][grp] >= max(cfg.z_threshold, cfg.core_fraction * peak)]
            ext = uv[core].max(axis=0) - uv[core].min(axis=0)
            found.append(
                TapIndication(
                    p=p[core].mean(axis=0),
                    size_m=(float(ext[0] + pitch[0]), float(ext[1] + pitch[1])),
                    area_m2=float(core.size * cell_area),
                    metric=name,
                    taps=np.sort(grp),
                    peak_z=peak,
                    core=np.sort(core),
                )
            )
    return TapMaps(
        p=p,
        uv=uv,
        values=values,
        smoothed=smoothed,
        z=z,
        grids=grids,
        origin_m=origin,
        pitch_m=pitch,
        windows_s=(half, full),
        indications=tuple(found),
        config=cfg,
    )


def render_map(image: ArrayLike, *, scale: int = 4) -> NDArray[np.uint8]:
    """(H·scale, W·scale, 3) BGR image of a smoothed log map, viridis over its finite range,
    row 0 (lowest v) at the bottom."""
    img = np.asarray(image, dtype=np.float64)
    f = img[np.isfinite(img)]
    lo, hi = (float(f.min()), float(f.max())) if f.size else (0.0, 1.0)
    rgb = colormap(img[::-1], lo, hi)
    big = np.repeat(np.repeat(rgb, scale, axis=0), scale, axis=1)
    return np.ascontiguousarray(big[..., ::-1])


def write_tap_outputs(
    maps: TapMaps, directory: str | Path, *, extra: dict[str, ArrayLike] | None = None
) -> dict[str, Path]:
    """Write ``taps.npz``, ``indications.json`` and one ``tap_<metric>.png`` per map.

    ``taps.npz``: per tap ``p`` (N, 3, base frame) [m], ``tau_s`` [s], ``k`` [N/m], ``E``,
    ``E_eps``, ``q`` (half period), ``q_full``, ``q_smoothed`` (log10, half period),
    ``indication`` (flags of the first configured metric), ``uv`` (N, 2) [m], the smoothed
    ``grid_<metric>`` maps (log10) with ``grid_origin_m`` and ``grid_cell_m``, plus ``extra``.

    Returns:
        The written files by name.
    """
    import cv2

    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    first = maps.config.metrics[0] if maps.config.metrics else "q"
    arrays: dict[str, Any] = {
        "p": maps.p,
        "uv": maps.uv,
        "tau_s": maps.values["tau"],
        "k": maps.values["k"],
        "E": maps.values["E"],
        "E_eps": maps.values["E_eps"],
        "q": maps.values["q"],
        "q_full": maps.values["q_full"],
        "q_smoothed": maps.smoothed["q"],
        "indication": maps.flagged(first),
        "indication_metric": np.array(first),
        "windows_s": np.asarray(maps.windows_s),
        "grid_origin_m": maps.origin_m,
        "grid_cell_m": np.array(maps.config.cell_m),
        **{f"grid_{k}": v for k, v in maps.grids.items()},
        **{f"z_{k}": v for k, v in maps.z.items()},
        **(extra or {}),
    }
    files = {"taps.npz": out / "taps.npz", "indications.json": out / "indications.json"}
    np.savez_compressed(files["taps.npz"], **arrays)
    doc = {
        "frame": "base",
        "rule": {
            "z_threshold": maps.config.z_threshold,
            "min_taps": maps.config.min_taps,
            "window_m": maps.config.window_m,
            "metrics": list(maps.config.metrics),
        },
        "indications": [i.to_dict() for i in maps.indications],
    }
    files["indications.json"].write_text(json.dumps(doc, indent=1))
    for name, grid in maps.grids.items():
        png = out / f"tap_{name}.png"
        cv2.imwrite(str(png), render_map(grid))
        files[png.name] = png
    return files


__all__ = [
    "METRIC_SIGN",
    "TapIndication",
    "TapMapConfig",
    "TapMaps",
    "render_map",
    "robust_z",
    "surface_frame",
    "tap_maps",
    "write_tap_outputs",
]
