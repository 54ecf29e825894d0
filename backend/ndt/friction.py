"""Friction as a surface-quality metric (thesis ch. 4.3, SPEC §5.7).

``μ = |F_t| / F_n`` from the F/T wrench in the tcp frame (tangential = x, y; normal = −z).
Because mechanical effects (spring leverage, Stribeck regime) shift μ from line to
line, values are comparable within a raster line, not across lines: the relative map
divides each value by its line's median.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from backend.core.arrays import F64

from .errors import NdtError


def friction_coefficient(wrench_tcp: ArrayLike, *, min_force_n: float = 5.0) -> F64:
    """``μ = sqrt(Fx² + Fy²) / (−Fz)`` (N,); NaN where the pressing force is below ``min_force_n``.

    Args:
        wrench_tcp: Wrenches (N, 6) in the tcp frame [N, N·m] (pressing: Fz < 0).
        min_force_n: Smallest normal force counted as contact [N].

    Raises:
        NdtError: Not an (N, 6) array.
    """
    w = np.asarray(wrench_tcp, dtype=np.float64)
    if w.ndim != 2 or w.shape[1] != 6:
        raise NdtError(f"wrench_tcp must have shape (N, 6), got {w.shape}", field="wrench_tcp")
    fn = -w[:, 2]
    ft = np.hypot(w[:, 0], w[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        mu = ft / fn
    return np.where(fn >= min_force_n, mu, np.nan)


def relative_to_line(mu: ArrayLike, line: ArrayLike) -> F64:
    """μ divided by the median μ of its raster line (N,); NaN stays NaN.

    Args:
        mu: Friction coefficients (N,).
        line: Raster line index (N,) of each value.
    """
    m = np.asarray(mu, dtype=np.float64).reshape(-1)
    ln = np.asarray(line).reshape(-1)
    if ln.shape != m.shape:
        raise NdtError(f"line has shape {ln.shape}, mu {m.shape}", field="line")
    out = np.full_like(m, np.nan)
    for k in np.unique(ln):
        sel = (ln == k) & np.isfinite(m)
        if np.any(sel):
            med = float(np.median(m[sel]))
            if med > 0.0:
                out[sel] = m[sel] / med
    return out


def line_statistics(mu: ArrayLike, line: ArrayLike) -> dict[int, dict[str, float]]:
    """Per line: median, mean, std and count of μ (finite values only)."""
    m = np.asarray(mu, dtype=np.float64).reshape(-1)
    ln = np.asarray(line).reshape(-1)
    out: dict[int, dict[str, float]] = {}
    for k in np.unique(ln):
        v = m[(ln == k) & np.isfinite(m)]
        if len(v):
            out[int(k)] = {
                "median": float(np.median(v)),
                "mean": float(v.mean()),
                "std": float(v.std()),
                "count": float(len(v)),
            }
    return out
