"""Random parts for generated scenes: the part, its support and its paint, in the part frame.

:func:`draw_part` draws a part kind (:data:`KINDS` with :data:`KIND_PROBABILITIES`) and
its parameters (docs/planning-suite.md):

* part kind: Wigley hull section 30 %, ``cfrp_plate``, ``holed_plate``, ``aerofoil`` and
  ``bowl`` 17.5 % each, parameters uniform in the ranges of :func:`_draw_hull` and
  :func:`_draw_flat`;
* support: hulls on two keel blocks 1 cm under the keel; the other parts on a table
  (or, for plates and aerofoils, two trestles) a few millimetres under their underside.

:func:`draw_paint` draws the paint: dark (every channel 0.02–0.12) with probability 0.3,
else each channel 0.15–0.95; speckle 0–0.15; the whole part glossy with probability
0.15. :mod:`sim.scene_draw` places the part, its station and obstacles in a scene.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from backend.core.arrays import F64

from .parts import PART_KINDS, Decorations, Part

KINDS: tuple[str, ...] = ("wigley_hull", "cfrp_plate", "holed_plate", "aerofoil", "bowl")
KIND_PROBABILITIES = (0.3, 0.175, 0.175, 0.175, 0.175)


def uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


@dataclass
class PartDraw:
    """A drawn part in its own frame, before the scene is assembled.

    Attributes:
        kind: Part kind.
        params: Its ``part.params``.
        holes: Through holes ``{at, radius}`` (part frame).
        z_cell: Height of the part frame's origin above the floor [m].
        footprint: ``(x0, x1, y0, y1)`` of a part lying on a support (part frame), or
            None for the upright hull.
        support: Support obstacles (part frame poses, see :func:`_box`).
        support_top: Height of the support's top in the part frame [m] (None: none a box
            may stand on).
        surface: The bare part (surface points and normals).
    """

    kind: str
    params: dict[str, Any]
    holes: list[dict[str, Any]]
    z_cell: float
    footprint: tuple[float, float, float, float] | None
    support: list[dict[str, Any]] = field(default_factory=list)
    support_top: float | None = None
    surface: Part | None = None


def box_obstacle(
    name: str, size: F64 | list[float], xyz: F64 | list[float], yaw: float = 0.0
) -> dict[str, Any]:
    return {
        "name": name,
        "type": "box",
        "size": [float(s) for s in size],
        "pose": {"xyz": [float(v) for v in xyz], "rpy": [0.0, 0.0, float(yaw)]},
    }


def _bare_part(kind: str, params: dict[str, Any]) -> Part:
    cls = PART_KINDS[kind]
    p = cls.Params.model_validate(params)  # type: ignore[attr-defined]
    return cls(p, Decorations())  # type: ignore[call-arg]


def _draw_hull(rng: np.random.Generator) -> PartDraw:
    L = uniform(rng, 8.0, 20.0)
    B = float(np.clip(L * uniform(rng, 0.22, 0.38), 2.0, 6.5))
    T = float(np.clip(B * uniform(rng, 0.25, 0.45), 0.9, 2.6))
    length = uniform(rng, 1.5, 3.5)
    x0 = uniform(rng, -0.42 * L, 0.42 * L - length)
    params = {"length": L, "beam": B, "draft": T, "x_start": x0, "x_end": x0 + length}
    part = _bare_part("wigley_hull", params)
    keel = uniform(rng, 0.3, 0.6)  # keel height above the floor
    holes = []
    for _ in range(int(rng.integers(0, 3))):
        x, z = uniform(rng, x0 + 0.2, x0 + length - 0.2), uniform(rng, -0.8 * T, -0.2 * T)
        p = part.surface(np.array([[z, x]]))[0]
        holes.append({"at": p.tolist(), "radius": uniform(rng, 0.05, 0.10)})
    h = keel - 0.01
    support = [
        box_obstacle(
            f"keel_block_{i}",
            [uniform(rng, 0.4, 0.6), uniform(rng, 0.25, 0.35), h],
            [x0 + f * length, 0.0, -T - 0.01 - 0.5 * h],
        )
        for i, f in enumerate((0.25, 0.75))
    ]
    return PartDraw("wigley_hull", params, holes, T + keel, None, support, None, part)


def _draw_flat(rng: np.random.Generator, kind: str) -> PartDraw:
    """A part lying on a table or trestles: plates, aerofoil, bowl."""
    holes: list[dict[str, Any]] = []
    if kind == "cfrp_plate":
        w, d = uniform(rng, 0.6, 1.6), uniform(rng, 0.4, 1.0)
        params: dict[str, Any] = {
            "width": w,
            "depth": d,
            "thickness": uniform(rng, 0.004, 0.010),
            "n_struts": int(rng.integers(0, 7)),
            "strut_width": uniform(rng, 0.03, 0.06),
            "strut_height": uniform(rng, 0.03, 0.08),
        }
        under = params["thickness"] + (params["strut_height"] if params["n_struts"] else 0.0)
        fp = (-0.5 * w, 0.5 * w, -0.5 * d, 0.5 * d)
    elif kind == "holed_plate":
        w, d = uniform(rng, 0.5, 1.4), uniform(rng, 0.4, 1.0)
        params = {"width": w, "depth": d, "thickness": uniform(rng, 0.003, 0.010)}
        under = params["thickness"]
        fp = (-0.5 * w, 0.5 * w, -0.5 * d, 0.5 * d)
        for _ in range(int(rng.integers(1, 4))):
            r = uniform(rng, 0.04, 0.10)
            if min(w, d) < 2 * r + 0.2:
                continue
            c = np.array(
                [
                    uniform(rng, -0.5 * w + 0.1 + r, 0.5 * w - 0.1 - r),
                    uniform(rng, -0.5 * d + 0.1 + r, 0.5 * d - 0.1 - r),
                ]
            )
            if all(np.hypot(*(c - h["at"][:2])) > r + h["radius"] + 0.05 for h in holes):
                holes.append({"at": [float(c[0]), float(c[1]), 0.0], "radius": r})
    elif kind == "aerofoil":
        span, chord = uniform(rng, 0.8, 1.6), uniform(rng, 0.35, 0.8)
        params = {
            "span": span,
            "chord": chord,
            "height": uniform(rng, 0.05, 0.18),
            "bow": uniform(rng, 0.0, 0.06),
            "thickness": uniform(rng, 0.003, 0.006),
        }
        under = params["thickness"]
        fp = (0.0, span, -0.5 * chord, 0.5 * chord)
    else:
        rim = uniform(rng, 0.15, 0.35)
        params = {
            "rim_radius": rim,
            "curvature_radius": rim / np.sin(np.radians(uniform(rng, 30, 65))),
            "thickness": uniform(rng, 0.003, 0.008),
        }
        under = params["thickness"]
        fp = (-rim, rim, -rim, rim)
    part = _bare_part(kind, params)
    top_cell = uniform(rng, 0.65, 0.9)  # the support's top above the floor
    top = -under - uniform(rng, 0.002, 0.01)  # ... in the part frame
    z_cell = top_cell - top
    cx, cy = 0.5 * (fp[0] + fp[1]), 0.5 * (fp[2] + fp[3])
    sx, sy = fp[1] - fp[0], fp[3] - fp[2]
    zc = top - 0.5 * top_cell
    if kind == "bowl" or rng.random() < 0.65:
        size = [sx * uniform(rng, 0.85, 1.2), sy * uniform(rng, 0.85, 1.2), top_cell]
        shift = rng.uniform(-0.05, 0.05, 2)
        support = [box_obstacle("table", size, [cx + shift[0], cy + shift[1], zc])]
    else:
        dx, depth = sx * uniform(rng, 0.3, 0.4), sy * uniform(rng, 0.9, 1.2)
        support = [
            box_obstacle(f"trestle_{i}", [0.08, depth, top_cell], [cx + s * dx, cy, zc])
            for i, s in enumerate((-1.0, 1.0))
        ]
    return PartDraw(kind, params, holes, z_cell, fp, support, top, part)


def support_extent(draw: PartDraw) -> tuple[float, float, float, float]:
    """``(x0, x1, y0, y1)`` covering the part's footprint and its support (part frame)."""
    assert draw.footprint is not None
    x0, x1, y0, y1 = draw.footprint
    for s in draw.support:
        c, h = np.asarray(s["pose"]["xyz"]), 0.5 * np.asarray(s["size"])
        x0, x1 = min(x0, c[0] - h[0]), max(x1, c[0] + h[0])
        y0, y1 = min(y0, c[1] - h[1]), max(y1, c[1] + h[1])
    return x0, x1, y0, y1


def draw_paint(rng: np.random.Generator) -> dict[str, Any]:
    dark = bool(rng.random() < 0.3)
    rgb = rng.uniform(0.02, 0.12, 3) if dark else rng.uniform(0.15, 0.95, 3)
    return {
        "paint_rgb": [float(c) for c in rgb],
        "speckle": uniform(rng, 0.0, 0.15),
        "glossy": bool(rng.random() < 0.15),
        "dark": dark,
    }


def random_surface_point(rng: np.random.Generator, draw: PartDraw) -> F64:
    part = draw.surface
    assert part is not None
    (u0, u1), (v0, v1) = part.domain()
    for _ in range(50):
        uv = np.array([[uniform(rng, u0, u1), uniform(rng, v0, v1)]])
        if part.in_domain(uv)[0]:
            return np.asarray(part.surface(uv)[0])
    return np.asarray(part.surface(np.array([[0.5 * (u0 + u1), 0.5 * (v0 + v1)]]))[0])


def draw_part(rng: np.random.Generator, kind: str) -> PartDraw:
    """A part of ``kind`` with its support, parameters drawn from ``rng`` (see the module)."""
    return _draw_hull(rng) if kind == "wigley_hull" else _draw_flat(rng, kind)


__all__ = [
    "KINDS",
    "KIND_PROBABILITIES",
    "PartDraw",
    "box_obstacle",
    "draw_paint",
    "draw_part",
    "random_surface_point",
    "support_extent",
    "uniform",
]
