"""QR codes in a capture's colour image: payloads and sub-pixel corners (SPEC §5.10).

Two decoders read the image: OpenCV's ``QRCodeDetectorAruco`` (several codes at once) and
zxing-cpp, which reads codes OpenCV locates but cannot decode (small, oblique) and
places the fourth corner — the one without a finder pattern — better. Their corners are
integer or extrapolated, so each side of a code is then fitted to the image: the outer
edge of the module grid against the light quiet zone, sampled along the side, a line by
RANSAC (dark boundary modules lie on it, light ones show the next edge one module in),
and the corners as the intersections of adjacent lines.

Corners are ``(4, 2)`` ``(u, v)`` [px] (pixel centres at integer coordinates) in the code's
own order: top-left, top-right, bottom-right, bottom-left, the first three at the finder
patterns.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from backend.core.arrays import F64, U8

Decoder = Literal["opencv", "zxing"]
COARSE_REACH_MODULES = 3.0
"""How far [modules] the coarse pass looks for a side's edge from the decoder's."""
FINE_REACH_MODULES = 1.0
"""How far [modules] the fine pass looks for a side's edge from the coarse one."""
INLIER_PX = 0.6
"""A side's edge sample is on its line within this distance [px]."""
CROP_SIDES_PX = (100, 125, 250)
"""Grid sizes [px] of the rectified crops an undecoded code is read from."""
MIN_INLIER_SHARE = 0.35
"""Share of a side's samples that must lie on the fitted line for the fit to be used."""


@dataclass(frozen=True)
class DecodedMarker:
    """One QR code found in an image.

    Attributes:
        payload: The decoded text.
        corners_px: (4, 2) corners ``(u, v)`` [px]: top-left, top-right, bottom-right,
            bottom-left of the module grid.
        decoder: Which decoder read the payload.
        refined: Whether every side was fitted to the image (else the decoder's corners).
    """

    payload: str
    corners_px: F64
    decoder: Decoder
    refined: bool


def _gray(image: NDArray[np.generic]) -> U8:
    import cv2

    a = np.asarray(image)
    if a.ndim == 3:
        a = cv2.cvtColor(np.ascontiguousarray(a[..., :3]), cv2.COLOR_RGB2GRAY)
    return np.ascontiguousarray(a, dtype=np.uint8)


def _opencv(gray: U8) -> list[tuple[str, F64]]:
    """(payload, corners) of every quadrilateral OpenCV finds; payload "" if undecoded."""
    import cv2

    ok, texts, points, _ = cv2.QRCodeDetectorAruco().detectAndDecodeMulti(gray)
    if not ok or points is None:
        return []
    return [
        (str(t), np.asarray(p, dtype=np.float64).reshape(4, 2))
        for t, p in zip(texts, points, strict=True)
    ]


def _zxing(gray: U8) -> list[tuple[str, F64]]:
    """(payload, corners) of every QR code zxing-cpp decodes."""
    import zxingcpp

    out = []
    qr_only = zxingcpp.BarcodeFormats(zxingcpp.BarcodeFormat.QRCode)
    for code in zxingcpp.read_barcodes(gray, formats=qr_only):
        if not code.valid or not code.text:
            continue
        pos = code.position
        corners = [pos.top_left, pos.top_right, pos.bottom_right, pos.bottom_left]
        out.append((str(code.text), np.array([[c.x, c.y] for c in corners], dtype=np.float64)))
    return out


def _decode_crop(gray: U8, corners: F64) -> str:
    """Payload of the code inside ``corners``, read by zxing-cpp from upright crops (for
    codes OpenCV locates but cannot decode); "" when none.

    The crop is tried at a few grid sizes, grey and binarised (Otsu): which one a small,
    oblique code decodes from varies.
    """
    import cv2

    for side in CROP_SIDES_PX:
        pad = side // 4  # quiet zone kept around the grid
        dst = np.array(
            [[pad, pad], [pad + side, pad], [pad + side, pad + side], [pad, pad + side]],
            dtype=np.float32,
        )
        H = cv2.getPerspectiveTransform(corners.astype(np.float32), dst)
        crop = cv2.warpPerspective(
            gray, H, (side + 2 * pad, side + 2 * pad), flags=cv2.INTER_AREA, borderValue=255
        )
        _, binary = cv2.threshold(crop, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
        for candidate in (crop, binary):
            found = _zxing(np.ascontiguousarray(candidate))
            if len(found) == 1:
                return found[0][0]
    return ""


def _fit_side(
    gray: F64, a: F64, b: F64, outward: F64, reach_px: float, *, outermost: bool
) -> tuple[F64, F64] | None:
    """The line (point, unit direction) of the outer edge along side a → b, or None.

    Samples the side every pixel (ends excluded) and, along ``outward`` (unit, away from
    the code) over ``reach_px`` on either side of a → b, takes the outermost strong rise
    in brightness (``outermost``: a coarse pass that tolerates a corner modules off) or
    the strongest (a fine pass near the edge), to a fraction of a pixel (parabola through
    the gradient peak).
    """
    from scipy.ndimage import map_coordinates

    length = float(np.linalg.norm(b - a))
    t = np.linspace(0.04, 0.96, max(8, int(length)))
    base = a[None] + t[:, None] * (b - a)[None]  # (S, 2)
    offsets = np.arange(-reach_px, reach_px + 0.25, 0.25)  # (O,) outward [px]
    pts = base[:, None, :] + offsets[None, :, None] * outward[None, None, :]  # (S, O, 2)
    profile = map_coordinates(gray, [pts[..., 1], pts[..., 0]], order=1, mode="nearest")
    grad = np.gradient(profile, axis=1)  # brightness rise outward per step
    threshold = 0.35 * float(np.percentile(grad.max(axis=1), 90))
    if threshold <= 0:
        return None
    strong = grad >= threshold
    if outermost:
        # The last strong local maximum: past it there is only the quiet zone.
        peak = strong & (grad >= np.roll(grad, 1, axis=1)) & (grad >= np.roll(grad, -1, axis=1))
        peak[:, [0, -1]] = False
        has = peak.any(axis=1)
        k = peak.shape[1] - 1 - np.argmax(peak[:, ::-1], axis=1)
    else:
        # The strongest rise: a dark boundary module against the quiet zone (a light one
        # shows a module edge further in, or the card's edge; RANSAC leaves those out).
        k = 1 + np.argmax(grad[:, 1:-1], axis=1)
        has = strong[np.arange(len(k)), k]
    if has.sum() < 8:
        return None
    rows = np.nonzero(has)[0]
    k = k[rows]
    g0, g1, g2 = (grad[rows, k + d] for d in (-1, 0, 1))
    denom = g0 - 2 * g1 + g2
    frac = np.where(np.abs(denom) > 1e-12, 0.5 * (g0 - g2) / np.where(denom == 0, 1, denom), 0)
    s = offsets[k] + np.clip(frac, -0.5, 0.5) * 0.25
    edge = base[rows] + s[:, None] * outward[None]  # (E, 2)
    return _ransac_line(edge, len(t))


def _ransac_line(edge: F64, n_samples: int) -> tuple[F64, F64] | None:
    """Line through the largest set of ``edge`` points within INLIER_PX, refined by total
    least squares; None when that set is under MIN_INLIER_SHARE of the samples."""
    rng = np.random.default_rng(0)
    n = len(edge)
    pairs = rng.integers(0, n, size=(min(200, n * n), 2))
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    p0, p1 = edge[pairs[:, 0]], edge[pairs[:, 1]]
    d = p1 - p0
    norm = np.linalg.norm(d, axis=1)
    keep = norm > 2.0
    if not keep.any():
        return None
    p0, d = p0[keep], d[keep] / norm[keep, None]
    normal = np.column_stack([-d[:, 1], d[:, 0]])  # (L, 2)
    dist = np.abs(((edge[None] - p0[:, None]) * normal[:, None]).sum(axis=2))  # (L, E)
    best = int(np.argmax((dist < INLIER_PX).sum(axis=1)))
    inliers = edge[dist[best] < INLIER_PX]
    if len(inliers) < MIN_INLIER_SHARE * n_samples:
        return None
    centre = inliers.mean(axis=0)
    _, _, vt = np.linalg.svd(inliers - centre, full_matrices=False)
    return centre, vt[0]


def _intersect(l1: tuple[F64, F64], l2: tuple[F64, F64]) -> F64 | None:
    (p, u), (q, v) = l1, l2
    A = np.column_stack([u, -v])
    if abs(np.linalg.det(A)) < 1e-6:
        return None
    s = np.linalg.solve(A, q - p)
    return np.asarray(p + s[0] * u, dtype=np.float64)


def _fit_quad(g: F64, c: F64, reach_modules: float, *, outermost: bool) -> F64 | None:
    """One pass of side fits from corners ``c`` (4, 2); None when a side cannot be fitted
    or a corner moves more than twice the reach."""
    centre = c.mean(axis=0)
    side = float(np.mean(np.linalg.norm(np.roll(c, -1, axis=0) - c, axis=1)))
    reach = reach_modules * side / 25.0  # modules of a version-2 grid
    lines = []
    for i in range(4):
        a, b = c[i], c[(i + 1) % 4]
        d = (b - a) / np.linalg.norm(b - a)
        out = np.array([d[1], -d[0]])
        if np.dot(out, 0.5 * (a + b) - centre) < 0:
            out = -out
        line = _fit_side(g, a, b, out, reach, outermost=outermost)
        if line is None:
            return None
        lines.append(line)
    fitted = []
    for i in range(4):
        x = _intersect(lines[(i - 1) % 4], lines[i])
        if x is None or np.linalg.norm(x - c[i]) > 2 * reach:
            return None
        fitted.append(x)
    return np.asarray(fitted, dtype=np.float64)


def refine_corners(gray: NDArray[np.generic], corners: F64) -> F64 | None:
    """Corners (4, 2) [px] of the code whose decoder corners are ``corners``, each side
    fitted to the image; None when a side cannot be fitted.

    A coarse pass (outermost edge within COARSE_REACH_MODULES) brings an extrapolated
    fourth corner onto the grid, a fine pass (strongest edge within FINE_REACH_MODULES)
    fits the sides (the coarse fit stands where the fine one fails).
    """
    return _refine(np.asarray(_gray(gray), dtype=np.float64), np.asarray(corners, dtype=np.float64))


def _refine(levels: F64, corners: F64) -> F64 | None:
    """:func:`refine_corners` on grey levels (H, W) already in float64."""
    coarse = _fit_quad(levels, corners, COARSE_REACH_MODULES, outermost=True)
    start = corners if coarse is None else coarse
    fine = _fit_quad(levels, start, FINE_REACH_MODULES, outermost=False)
    return coarse if fine is None else fine


def decode_markers(image: NDArray[np.generic], *, refine: bool = True) -> tuple[DecodedMarker, ...]:
    """Every QR code in ``image`` ((H, W, 3) RGB or (H, W) grey, uint8), by payload.

    A payload read by both decoders is one marker (zxing-cpp's corners, which place the
    fourth corner better); a code OpenCV locates but neither decodes is read again from a
    rectified crop. A payload seen twice in one image is kept once.

    Returns:
        The markers sorted by payload.
    """
    gray = _gray(image)
    levels = gray.astype(np.float64)  # the side fits sample it bilinearly
    found: dict[str, tuple[F64, Decoder]] = {}
    for text, corners in _zxing(gray):
        found[text] = (corners, "zxing")
    for text, corners in _opencv(gray):
        if not text:
            # Located, not decoded: read the rectified crop, from fitted corners (OpenCV's
            # fourth corner can be modules off on a small, oblique code).
            fitted = _refine(levels, corners)
            text = _decode_crop(gray, corners if fitted is None else fitted)
            if not text:
                continue
        if text not in found:
            found[text] = (corners, "opencv")
    out = []
    for text, (corners, decoder) in sorted(found.items()):
        fitted = _refine(levels, corners) if refine else None
        out.append(
            DecodedMarker(text, corners if fitted is None else fitted, decoder, fitted is not None)
        )
    return tuple(out)
