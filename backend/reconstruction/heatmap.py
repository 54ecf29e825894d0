"""C-scan / friction heat maps as PNG with axes in mm and a colour bar (OpenCV drawing).

The colours are ``backend.ndt.colormap`` (OpenCV's viridis, the one table every view uses)
on a fixed range per quantity (``backend.ndt.scale_for``); the image is BGRA: cells no
probe face covered are transparent, scanned cells without a reading (the gate found no
echo) are grey.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from backend.ndt import CScanGrid, Scale, colormap

NO_DATA_RGB = (90, 90, 90)
"""Cells and vertices without data: a darker grey than the page's, to stand out on white."""
_MARGIN_L, _MARGIN_B, _MARGIN_T, _BAR_W = 70, 50, 34, 90


def _nice_step(span: float, n: int = 6) -> float:
    raw = span / max(n, 1)
    mag = 10 ** np.floor(np.log10(max(raw, 1e-12)))
    for m in (1, 2, 5, 10):
        if raw <= m * mag:
            return float(m * mag)
    return float(10 * mag)


def colorize(image: ArrayLike, vmin: float, vmax: float) -> NDArray[np.uint8]:
    """BGR image (H, W, 3) of values in the shared viridis map; NaN cells are grey."""
    rgb = colormap(image, vmin, vmax, nan_rgb=NO_DATA_RGB)
    return np.ascontiguousarray(rgb[..., ::-1])


def render_heatmap(
    image: ArrayLike,
    origin_m: ArrayLike,
    cell_m: float,
    *,
    title: str,
    unit: str,
    scale: float = 1.0,
    px_per_cell: int | None = None,
    vmin: float | None = None,
    vmax: float | None = None,
    scanned: ArrayLike | None = None,
) -> NDArray[np.uint8]:
    """Render a map (H, W) (row i at y0 + i·cell) as a BGRA image with mm axes and a colour bar.

    Args:
        image: Values (H, W); NaN = no reading (grey where ``scanned``, else transparent).
        origin_m: (x0, y0) of cell (0, 0)'s lower corner [m].
        cell_m: Cell edge [m].
        title: Title text.
        unit: Unit shown on the colour bar (after ``scale`` is applied).
        scale: Factor applied to the values for display (e.g. 1e6 for µs).
        px_per_cell: Pixels per cell; default fits about 700 px.
        vmin: Shown value (after ``scale``) of the first colour; default the 1st percentile.
        vmax: Shown value of the last colour; default the 99th percentile.
        scanned: (H, W) cells under a probe face; default the finite cells.
    """
    v = np.asarray(image, dtype=np.float64) * scale
    h, w = v.shape
    k = px_per_cell or max(1, min(8, int(700 / max(h, w, 1))))
    fin = v[np.isfinite(v)]
    lo, hi = (
        (float(np.percentile(fin, 1)), float(np.percentile(fin, 99))) if fin.size else (0.0, 1.0)
    )
    vmin = lo if vmin is None else float(vmin)
    vmax = hi if vmax is None else float(vmax)
    if vmax <= vmin:
        vmax = vmin + 1e-12 + abs(vmin) * 1e-6
    seen = np.isfinite(v) if scanned is None else np.asarray(scanned, dtype=bool)
    # Row 0 is the lowest y: flip so y grows upward on screen.
    cells = np.concatenate(
        [colorize(v[::-1], vmin, vmax), np.where(seen[::-1], 255, 0)[..., None]], axis=2
    ).astype(np.uint8)
    body = cv2.resize(cells, (w * k, h * k), interpolation=cv2.INTER_NEAREST)
    H = h * k + _MARGIN_T + _MARGIN_B
    W = w * k + _MARGIN_L + _BAR_W
    canvas = np.full((H, W, 4), 255, dtype=np.uint8)
    canvas[_MARGIN_T : _MARGIN_T + h * k, _MARGIN_L : _MARGIN_L + w * k] = body
    font, black = cv2.FONT_HERSHEY_SIMPLEX, (0, 0, 0, 255)
    cv2.putText(canvas, title, (_MARGIN_L, 22), font, 0.55, black, 1, cv2.LINE_AA)
    x0, y0 = (np.asarray(origin_m, dtype=np.float64) * 1e3).tolist()
    xs, ys = w * cell_m * 1e3, h * cell_m * 1e3
    step = _nice_step(max(xs, ys))
    bottom = _MARGIN_T + h * k
    for tx in np.arange(np.ceil(x0 / step) * step, x0 + xs + 1e-9, step):
        px = int(_MARGIN_L + (tx - x0) / (cell_m * 1e3) * k)
        cv2.line(canvas, (px, bottom), (px, bottom + 5), black, 1)
        cv2.putText(canvas, f"{tx:.0f}", (px - 12, bottom + 18), font, 0.38, black, 1, cv2.LINE_AA)
    for ty in np.arange(np.ceil(y0 / step) * step, y0 + ys + 1e-9, step):
        py = int(bottom - (ty - y0) / (cell_m * 1e3) * k)
        cv2.line(canvas, (_MARGIN_L - 5, py), (_MARGIN_L, py), black, 1)
        cv2.putText(canvas, f"{ty:.0f}", (5, py + 4), font, 0.38, black, 1, cv2.LINE_AA)
    cv2.putText(
        canvas, "x [mm]", (_MARGIN_L + w * k // 2 - 20, H - 8), font, 0.45, black, 1, cv2.LINE_AA
    )
    cv2.putText(canvas, "y [mm]", (5, _MARGIN_T - 6), font, 0.4, black, 1, cv2.LINE_AA)
    # Colour bar.
    bx = _MARGIN_L + w * k + 15
    bh = h * k
    ramp = np.linspace(vmax, vmin, max(bh, 2))[:, None].repeat(16, axis=1)
    canvas[_MARGIN_T : _MARGIN_T + bh, bx : bx + 16, :3] = colorize(ramp, vmin, vmax)[:bh]
    for frac in (0.0, 0.5, 1.0):
        val = vmax - frac * (vmax - vmin)
        py = int(_MARGIN_T + frac * (bh - 1))
        cv2.putText(canvas, f"{val:.3g}", (bx + 20, py + 4), font, 0.36, black, 1, cv2.LINE_AA)
    cv2.putText(canvas, unit, (bx, _MARGIN_T - 6), font, 0.4, black, 1, cv2.LINE_AA)
    return canvas


def render_layer(grid: CScanGrid, scale: Scale, *, title: str | None = None) -> NDArray[np.uint8]:
    """A map on its fixed scale (``backend.ndt.scale_for``): BGRA, un-scanned transparent."""
    return render_heatmap(
        grid.image,
        grid.origin_m,
        grid.cell_m,
        title=title or scale.title,
        unit=scale.display_unit,
        scale=scale.factor,
        vmin=scale.vmin,
        vmax=scale.vmax,
        scanned=grid.count > 0,
    )


def write_heatmap_png(
    path: str, image: ArrayLike, origin_m: ArrayLike, cell_m: float, **kw: object
) -> None:
    """Render with :func:`render_heatmap` and write a PNG."""
    img = render_heatmap(image, origin_m, cell_m, **kw)  # type: ignore[arg-type]
    cv2.imwrite(path, img)
