"""Depth post-processing before the cloud: edge-preserving smoothing, and the gaps of
the depth image that are the part's surface, filled.

**Smoothing** (:func:`smooth_depth`, like the RealSense SDK's spatial filter): a bilateral
filter of the depth image whose range kernel is ``SMOOTH_SIGMA_M`` [m], so steps of a
few centimetres (a part's edge, a hole's rim) stay sharp; where the local noise (mean
absolute deviation from the 5 × 5 median) exceeds ``NOISY_ABOVE_M`` — a glossy coat, σ up
to ~5 mm at 0.7 m — a wider one (``NOISY_PX``, ``NOISY_SIGMA_M``) brings it to about a
millimetre. Pixels without depth stay without and take no part.

**Gaps**: a D415 loses depth where a glossy surface reflects its projector back (glare) and at
random on specular and dark paint; the colour image still shows the surface there. A
through-hole (a port hole) or the background shows something else in colour. A gap of
the depth image in ``mask`` (an 8-connected component of the mask's pixels without depth,
so a gap is cut where it leaves the mask) is filled when

- the valid pixels of its ring (``RING_PX`` wide) are at least ``MIN_RING_VALID`` of the
  ring and number ≥ 20,
- its colour matches the ring's: the mean colours differ by at most
  ``max(COLOUR_ABS, COLOUR_REL · |ring colour|)`` (8-bit units), and
- the ring is one smooth surface: inverse depth as a quadratic in the pixel coordinates
  (exact for a plane) fits the ring's depths with an RMS residual ≤ ``FIT_RMS_M`` and
  no residual beyond ``FIT_MAX_M``.

The gap then takes the fitted depth. Only pixels of ``mask`` (the operator's region) are
changed; the fill is an interpolation the plan reports (``depth_filled_px``). A gap brighter
than its ring (a through-hole onto a lit floor, or glare) is refused by the colour rule:
telling glare from a hole by colour alone is not safe.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from backend.core.arrays import F32, Bool

RING_PX = 6
MIN_RING_VALID = 0.5
COLOUR_ABS = 8.0
COLOUR_REL = 0.15
FIT_RMS_M = 0.002
FIT_MAX_M = 0.008
MAX_RING_SAMPLES = 4000

SMOOTH_PX = 7
SMOOTH_SIGMA_PX = 3.0
SMOOTH_SIGMA_M = 0.006
NOISY_PX = 11
NOISY_SIGMA_PX = 5.0
NOISY_SIGMA_M = 0.015
NOISY_ABOVE_M = 0.0015
NOISE_WINDOW_PX = 15


def smooth_depth(depth_m: F32) -> F32:
    """Edge-preserving smoothing of a depth image (H, W) [m] (0: no data), see the
    module docstring."""
    import cv2
    from scipy.ndimage import uniform_filter

    D = np.asarray(depth_m, dtype=np.float32)
    valid = D > 0
    if not valid.any():
        return D.copy()
    # no-data pixels sit far in range from every surface, so they get no weight
    far = np.where(valid, D, np.float32(-1.0))
    light = cv2.bilateralFilter(far, SMOOTH_PX, SMOOTH_SIGMA_M, SMOOTH_SIGMA_PX)
    strong = cv2.bilateralFilter(far, NOISY_PX, NOISY_SIGMA_M, NOISY_SIGMA_PX)
    # local noise: mean |depth − its 5 × 5 median| over the valid pixels about each one
    dev = np.where(valid, np.abs(D - cv2.medianBlur(far, 5)), 0.0).astype(np.float32)
    wsum = uniform_filter(valid.astype(np.float32), NOISE_WINDOW_PX)
    noise = uniform_filter(np.minimum(dev, 0.05), NOISE_WINDOW_PX) / np.maximum(wsum, 1e-6)
    out = np.where(noise > NOISY_ABOVE_M, strong, light)
    return np.where(valid, out, np.float32(0.0)).astype(np.float32)


@dataclass(frozen=True)
class FilledDepth:
    """Depth with the part's dropouts filled.

    Attributes:
        depth_m: (H, W) float32 depth [m], the filled gaps included.
        filled: (H, W) pixels that took a fitted depth.
        n_gaps: Gaps that met the rules (and touched the mask).
        n_refused: Gaps in the mask left empty (colour, ring or fit rule).
    """

    depth_m: F32
    filled: Bool
    n_gaps: int
    n_refused: int


def fill_surface_gaps(depth_m: F32, rgb: NDArray[np.uint8], mask: Bool) -> FilledDepth:
    """Fill the gaps of ``depth_m`` (0: no data) inside ``mask`` that are the part's
    surface (see the module docstring).

    Args:
        depth_m: (H, W) depth along the optical axis [m].
        rgb: (H, W, 3) colour image registered to the depth.
        mask: (H, W) pixels that may be filled.
    """
    import cv2

    D = np.asarray(depth_m, dtype=np.float32)
    valid = D > 0
    out = D.copy()
    filled = np.zeros(D.shape, dtype=bool)
    # Gaps are cut at the mask's border: a glare spot in the region that runs out of it
    # into the part's edge dropouts and the background beyond is judged on its own.
    inside = np.asarray(mask, dtype=bool)
    gaps = (~valid & inside).astype(np.uint8)
    _, lab, stats, _ = cv2.connectedComponentsWithStats(gaps, connectivity=8)
    touched = np.unique(lab[inside & ~valid])
    touched = touched[touched > 0]
    H, W = D.shape
    colour = rgb[..., :3].astype(np.float64)
    kernel = np.ones((2 * RING_PX + 1, 2 * RING_PX + 1), np.uint8)
    n_ok = n_refused = 0
    for k in touched:
        x, y, w, h, _ = stats[k]
        x0, y0 = max(x - RING_PX, 0), max(y - RING_PX, 0)
        x1, y1 = min(x + w + RING_PX, W), min(y + h + RING_PX, H)
        sub = lab[y0:y1, x0:x1] == k
        ring = cv2.dilate(sub.astype(np.uint8), kernel).astype(bool) & ~sub
        rv = ring & valid[y0:y1, x0:x1]
        if rv.sum() < max(20, MIN_RING_VALID * ring.sum()):
            n_refused += 1
            continue
        c_in = colour[y0:y1, x0:x1][sub].mean(axis=0)
        c_ring = colour[y0:y1, x0:x1][rv].mean(axis=0)
        allowed = max(COLOUR_ABS, COLOUR_REL * float(np.linalg.norm(c_ring)))
        if float(np.linalg.norm(c_in - c_ring)) > allowed:
            n_refused += 1
            continue
        vv, uu = np.nonzero(rv)
        if vv.size > MAX_RING_SAMPLES:
            pick = np.linspace(0, vv.size - 1, MAX_RING_SAMPLES).astype(np.int64)
            vv, uu = vv[pick], uu[pick]
        d = D[y0:y1, x0:x1][vv, uu].astype(np.float64)
        # scaled pixel coordinates keep the normal equations well conditioned
        cu, cv, s = 0.5 * (x0 + x1), 0.5 * (y0 + y1), max(x1 - x0, y1 - y0, 1)
        A = _quadratic((uu + x0 - cu) / s, (vv + y0 - cv) / s)
        coef, *_ = np.linalg.lstsq(A, 1.0 / d, rcond=None)
        res = 1.0 / np.maximum(A @ coef, 1e-6) - d
        if np.sqrt(np.mean(res * res)) > FIT_RMS_M or np.abs(res).max() > FIT_MAX_M:
            n_refused += 1
            continue
        fill = sub & mask[y0:y1, x0:x1]
        fv, fu = np.nonzero(fill)
        inv = _quadratic((fu + x0 - cu) / s, (fv + y0 - cv) / s) @ coef
        ok = inv > 0
        out[fv[ok] + y0, fu[ok] + x0] = (1.0 / inv[ok]).astype(np.float32)
        filled[fv[ok] + y0, fu[ok] + x0] = True
        n_ok += 1
    return FilledDepth(out, filled, n_ok, n_refused)


def _quadratic(u: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Design matrix (N, 6) of a quadratic in (u, v)."""
    return np.column_stack([np.ones_like(u), u, v, u * u, u * v, v * v])
