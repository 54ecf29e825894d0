"""Random operator regions on a capture's image: rectangles and polygons, with or without holes.

:func:`draw_region` (distributions in docs/planning-suite.md):

* the visible part: the image pixels (on an 8 px grid) whose camera ray hits the part;
* the size: ``s = 1`` (the near-whole-image rectangle [63, 35]–[1215, 683]) with
  probability 0.2, else ``s ~ U(0, 1)``; the outer box is the corner-wise blend of a small
  box — centred on a random visible part pixel, the aspect of the visible part's bounding
  box, its area 35 % of the visible part's — and the near-whole-image box, by ``s``;
  ``s`` grows in steps of 0.1 until the region holds ≥ 30 % of the visible part
  (at ``s = 1`` a polygon that still holds less becomes the box);
* the shape: the box itself (probability 0.5) or a star-shaped polygon of 5–10 vertices
  on the ellipse inscribed in it, each at 0.75–1 of the ellipse's radius;
* holes: with probability 0.35, one or two inner polygons (a 12–24-gon or a rectangle,
  3–12 % of the outer area each) inside the outer polygon and apart from each other, so
  that the even-odd rule cuts them out; left out when they would bring the region below
  30 % of the visible part.

Every vertex lies inside the near-whole-image box, so inside the 1280 × 720 image.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from backend.core.arrays import F64
from backend.perception import Roi, polygon_mask, rectangle

from .capture import Capture
from .world import World

NEAR_WHOLE_IMAGE = (63.0, 35.0, 1215.0, 683.0)
"""(u0, v0, u1, v1) of the largest region [px]."""
MIN_PART_SHARE = 0.30
"""A region holds at least this share of the visible part's pixels."""
MIN_VISIBLE = 0.03
"""The part must cover at least this share of the image."""
GRID_PX = 8


@dataclass(frozen=True)
class RegionDraw:
    """A drawn region.

    Attributes:
        roi: The polygons (outer first, then holes), pixel coordinates.
        shape: ``rectangle`` or ``polygon`` (the outer polygon).
        n_holes: Inner hole polygons.
        size: The blend ``s`` between the small box and the near-whole-image box.
        part_share: Share of the visible part's pixels the region selects.
        visible_share: Share of the image the part covers.
    """

    roi: Roi
    shape: Literal["rectangle", "polygon"]
    n_holes: int
    size: float
    part_share: float
    visible_share: float

    def info(self) -> dict[str, Any]:
        return {
            "roi_shape": self.shape,
            "roi_holes": self.n_holes,
            "roi_size": round(self.size, 3),
            "roi_part_share": round(self.part_share, 3),
            "visible_share": round(self.visible_share, 3),
        }


def visible_part_mask(
    world: World, station: int, capture: Capture, grid_px: int = GRID_PX
) -> NDArray[np.bool_]:
    """(H // grid, W // grid) True where the ray through the grid pixel hits the part.

    Grid cell (i, j) is pixel ``(u, v) = (grid/2 + j·grid, grid/2 + i·grid)``.
    """
    H, W = capture.depth_m.shape
    K = capture.K
    v, u = np.mgrid[grid_px // 2 : H : grid_px, grid_px // 2 : W : grid_px]
    d = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones(u.shape)], -1)
    d = d.reshape(-1, 3)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    T = world.T_cell_base[station] @ capture.T_base_camera
    dc = np.ascontiguousarray(d @ T[:3, :3].T)
    hits = world.cast(np.ascontiguousarray(np.broadcast_to(T[:3, 3], dc.shape)), dc)
    return np.asarray(hits.geometry == 0).reshape(u.shape)


def _star_shape(rng: np.random.Generator) -> F64:
    """(K, 2) polar angles [rad] and radius fractions of a star-shaped polygon's vertices."""
    k = int(rng.integers(5, 11))
    if rng.random() < 0.5:
        a = np.sort(rng.uniform(0, 2 * np.pi, k))
    else:
        a = np.linspace(0, 2 * np.pi, k, endpoint=False) + rng.uniform(0, 2 * np.pi)
    return np.column_stack([a, rng.uniform(0.75, 1.0, k)])


def _star(shape: F64, box: F64) -> F64:
    """The star polygon ``shape`` on the ellipse inscribed in ``box`` (u0, v0, u1, v1)."""
    u0, v0, u1, v1 = box
    a, r = shape[:, 0], shape[:, 1]
    cu, cv, ru, rv = 0.5 * (u0 + u1), 0.5 * (v0 + v1), 0.5 * (u1 - u0), 0.5 * (v1 - v0)
    return np.column_stack([cu + r * ru * np.cos(a), cv + r * rv * np.sin(a)])


def _hole(rng: np.random.Generator, box: F64, area: float) -> F64:
    u0, v0, u1, v1 = box
    cu = 0.5 * (u0 + u1) + 0.45 * 0.5 * (u1 - u0) * _sym(rng)
    cv = 0.5 * (v0 + v1) + 0.45 * 0.5 * (v1 - v0) * _sym(rng)
    if rng.random() < 0.5:
        r = np.sqrt(area / np.pi)
        a = np.linspace(0, 2 * np.pi, int(rng.integers(12, 25)), endpoint=False)
        return np.column_stack([cu + r * np.cos(a), cv + r * np.sin(a)])
    aspect = float(rng.uniform(0.5, 2.0))
    hw, hh = 0.5 * np.sqrt(area * aspect), 0.5 * np.sqrt(area / aspect)
    return rectangle(cu - hw, cv - hh, cu + hw, cv + hh)


def _sym(rng: np.random.Generator) -> float:
    return float(rng.uniform(-1.0, 1.0))


def _area(poly: F64) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def draw_region(
    rng: np.random.Generator, world: World, station: int, capture: Capture
) -> RegionDraw | None:
    """A random region on the capture's image (see the module docstring).

    Returns:
        The region, or None when the part covers less than :data:`MIN_VISIBLE` of the image.
    """
    H, W = capture.depth_m.shape
    vis = visible_part_mask(world, station, capture)
    visible_share = float(vis.mean())
    if visible_share < MIN_VISIBLE:
        return None
    g = GRID_PX
    ii, jj = np.nonzero(vis)
    pu, pv = g // 2 + jj * g, g // 2 + ii * g
    full = np.array(NEAR_WHOLE_IMAGE)
    inside = (pu >= full[0]) & (pu <= full[2]) & (pv >= full[1]) & (pv <= full[3])
    if not inside.any():
        return None
    pu, pv = pu[inside], pv[inside]
    bw, bh = float(np.ptp(pu) + g), float(np.ptp(pv) + g)
    area = 0.35 * pu.size * g * g
    w = min(np.sqrt(area * bw / bh), full[2] - full[0])
    h = min(area / w, full[3] - full[1])
    k = int(rng.integers(pu.size))
    cu = float(np.clip(pu[k], full[0] + w / 2, full[2] - w / 2))
    cv = float(np.clip(pv[k], full[1] + h / 2, full[3] - h / 2))
    small = np.array([cu - w / 2, cv - h / 2, cu + w / 2, cv + h / 2])
    s = 1.0 if rng.random() < 0.2 else float(rng.uniform(0.0, 1.0))
    star = _star_shape(rng) if rng.random() < 0.5 else None
    n_holes = int(rng.choice(3, p=[0.65, 0.2, 0.15]))
    while True:
        box = small + s * (full - small)
        outer = rectangle(*box) if star is None else _star(star, box)
        m = polygon_mask(outer, W, H)
        if float(m[pv, pu].mean()) >= MIN_PART_SHARE or s >= 1.0:
            break
        s = min(1.0, s + 0.1)
    holes: list[F64] = []
    taken = np.zeros((H, W), dtype=bool)
    for _ in range(n_holes):
        for _try in range(10):
            hole = _hole(rng, box, float(rng.uniform(0.03, 0.12)) * _area(outer))
            hm = polygon_mask(hole, W, H)
            if hm.any() and not (hm & ~m).any() and not (hm & taken).any():
                holes.append(hole)
                taken |= hm
                break
    sel = m & ~taken
    if holes and float(sel[pv, pu].mean()) < MIN_PART_SHARE:
        holes, sel = [], m  # the holes would leave too little of the part
    if star is not None and float(sel[pv, pu].mean()) < MIN_PART_SHARE:
        star, holes = None, []  # even the largest star misses the part: the whole box
        outer = rectangle(*box)
        sel = polygon_mask(outer, W, H)
    roi = Roi((outer, *holes))
    return RegionDraw(
        roi,
        "rectangle" if star is None else "polygon",
        len(holes),
        s,
        float(sel[pv, pu].mean()),
        visible_share,
    )


__all__ = ["MIN_PART_SHARE", "NEAR_WHOLE_IMAGE", "RegionDraw", "draw_region", "visible_part_mask"]
