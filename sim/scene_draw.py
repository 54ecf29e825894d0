"""Random scenes: a part, its paint and support, obstacles near it, one robot station.

:func:`draw_scene` returns a validated :class:`sim.scene.Scene` (the schema of
``sim/scenes/*.yaml``) with a single station. Distributions (docs/planning-suite.md):

* the part, its support and paint: :mod:`sim.part_draw`; 0–2 glossy patches;
* 0–3 obstacles near the region the station looks at — posts (cylinders from the
  floor), boxes (on the floor or the table) and rails (long thin horizontal boxes) —
  each at least :data:`PART_CLEARANCE_M` from the part, off the support and clear of
  the robot's pedestal; a draw that fails these tests is drawn again (up to 10 times,
  then left out);
* the station: the robot base at a random stand-off, height, lateral offset and yaw
  around a pose facing the target point the capture looks at.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import trimesh

from backend.core.arrays import F64
from backend.core.transforms import make_T, rpy_to_matrix, transform_points

from .part_draw import (
    KIND_PROBABILITIES,
    KINDS,
    PartDraw,
    box_obstacle,
    draw_paint,
    draw_part,
    random_surface_point,
    support_extent,
    uniform,
)
from .scene import Scene, scene_from_dict

PART_CLEARANCE_M = 0.02
"""Smallest distance between an obstacle and the part surface [m]."""
PEDESTAL_RADIUS_M = 0.12
"""Radius of the robot's pedestal, a cylinder from the floor to the base [m]."""
PEDESTAL_CLEARANCE_M = 0.15
"""Smallest distance between an obstacle and the pedestal (or the base link above it) [m]."""


@dataclass(frozen=True)
class _Station:
    target: F64  # look-at point on the surface (part frame)
    base: F64  # robot base origin (part frame)
    yaw: float  # base yaw in the part frame [rad]
    distance: float  # camera stand-off [m]
    info: dict[str, float]


def _station_hull(rng: np.random.Generator, draw: PartDraw) -> _Station:
    part, p = draw.surface, draw.params
    assert part is not None
    x0, x1, T = p["x_start"], p["x_end"], p["draft"]
    length = x1 - x0
    uv = np.array(
        [[uniform(rng, -0.75 * T, -0.25 * T), uniform(rng, x0 + 0.25 * length, x1 - 0.25 * length)]]
    )
    P, n = part.surface(uv)[0], part.normals(uv)[0]
    n_h = np.array([n[0], n[1], 0.0]) / np.hypot(n[0], n[1])
    t_h = np.array([-n_h[1], n_h[0], 0.0])
    d, lat, dz = uniform(rng, 0.7, 1.0), uniform(rng, -0.25, 0.25), uniform(rng, -0.65, -0.15)
    base = P + d * n_h + lat * t_h + np.array([0.0, 0.0, dz])
    base[2] = max(base[2], 0.3 - draw.z_cell)  # the platform is at least 0.3 m high
    return _face(
        rng,
        P,
        base,
        uniform(rng, 0.6, 1.0),
        {"standoff_m": d, "lateral_m": lat, "height_m": base[2] - P[2]},
    )


def _station_flat(rng: np.random.Generator, draw: PartDraw) -> _Station:
    part, fp = draw.surface, draw.footprint
    assert part is not None and fp is not None
    ex = support_extent(draw)
    side = int(rng.integers(0, 4))
    axis, sign = side // 2, 1.0 if side % 2 == 0 else -1.0
    u_h = np.zeros(3)
    u_h[axis] = sign
    t_h = np.array([-u_h[1], u_h[0], 0.0])
    edge = ex[2 * axis + (1 if sign > 0 else 0)] * sign  # support edge along u_h
    gap = uniform(rng, 0.12, 0.35)
    centre = np.array([0.5 * (fp[0] + fp[1]), 0.5 * (fp[2] + fp[3]), 0.0])
    half_t = 0.5 * (fp[3] - fp[2] if axis == 0 else fp[1] - fp[0])
    lat = uniform(rng, -0.4, 0.4) * 2 * half_t
    base = centre.copy()
    base[axis] = sign * (edge + gap + PEDESTAL_RADIUS_M)
    base += lat * t_h
    base[2] = max(uniform(rng, -0.3, 0.05), 0.2 - draw.z_cell)
    reach = uniform(rng, 0.45, 0.8)
    P = base - reach * u_h + uniform(rng, -0.15, 0.15) * t_h
    m = 0.04
    P[0] = np.clip(P[0], fp[0] + m, fp[1] - m)
    P[1] = np.clip(P[1], fp[2] + m, fp[3] - m)
    if draw.kind == "bowl":
        rim = draw.params["rim_radius"]
        rho = np.hypot(P[0], P[1])
        if rho > 0.8 * rim:
            P[:2] *= 0.8 * rim / rho
    P = part.surface(part.uv_of(P[None]))[0]
    info = {"standoff_m": gap, "lateral_m": lat, "height_m": base[2], "reach_m": reach}
    return _face(rng, P, base, uniform(rng, 0.5, 0.85), info)


def _face(
    rng: np.random.Generator, target: F64, base: F64, distance: float, info: dict[str, float]
) -> _Station:
    """Yaw the base toward the target, then off it by up to ±20°."""
    to = target - base
    dyaw = uniform(rng, -np.radians(20), np.radians(20))
    yaw = float(np.arctan2(to[1], to[0]) + dyaw)
    return _Station(target, base, yaw, distance, {**info, "yaw_offset_rad": dyaw})


def _fcl(mesh: trimesh.Trimesh) -> Any:
    from backend.planning import fcl_mesh

    return fcl_mesh(mesh.vertices, mesh.faces)


def _distance(a: Any, b: Any) -> float:
    import fcl

    return float(fcl.distance(a, b, fcl.DistanceRequest(), fcl.DistanceResult()))


def _obstacle_mesh(o: dict[str, Any]) -> trimesh.Trimesh:
    mesh: trimesh.Trimesh
    if o["type"] == "box":
        mesh = trimesh.creation.box(extents=o["size"])
    else:
        mesh = trimesh.creation.cylinder(radius=o["radius"], height=o["height"], sections=32)
    mesh.apply_transform(make_T(rpy_to_matrix(o["pose"]["rpy"]), o["pose"]["xyz"]))
    return mesh


def _touches(
    mesh: trimesh.Trimesh, other: trimesh.Trimesh, other_fcl: Any, clearance: float
) -> bool:
    """True when ``mesh`` (closed) comes within ``clearance`` of ``other`` or encloses part of it."""
    if _distance(_fcl(mesh), other_fcl) < clearance:
        return True
    return bool(np.any(mesh.contains(other.vertices)))


def _draw_obstacle(
    rng: np.random.Generator, i: int, P: F64, out_h: F64, along: F64, table_top: float | None
) -> dict[str, Any]:
    """One obstacle near the cell point ``P`` (the target); ``out_h`` points to the robot."""
    kind = ("post", "box", "rail")[int(rng.choice(3, p=[0.4, 0.3, 0.3]))]
    phi = uniform(rng, 0.0, 2 * np.pi)
    ring = np.array([np.cos(phi), np.sin(phi), 0.0])
    if kind == "post":
        top = max(P[2] + uniform(rng, -0.3, 0.4), 0.3)
        xy = P + uniform(rng, 0.3, 1.0) * ring
        return {
            "name": f"post_{i}",
            "type": "cylinder",
            "radius": uniform(rng, 0.025, 0.08),
            "height": top,
            "pose": {"xyz": [xy[0], xy[1], 0.5 * top], "rpy": [0.0, 0.0, 0.0]},
        }
    if kind == "box":
        sx, sy = uniform(rng, 0.1, 0.45), uniform(rng, 0.1, 0.45)
        xy = P + uniform(rng, 0.25, 0.9) * ring
        if table_top is not None and rng.random() < 0.5:
            h = uniform(rng, 0.05, 0.3)
            z = table_top + 0.5 * h
        else:
            h = max(P[2] + uniform(rng, -0.4, 0.2), 0.1)
            z = 0.5 * h
        return box_obstacle(f"box_{i}", [sx, sy, h], [xy[0], xy[1], z], uniform(rng, 0.0, np.pi))
    length, cs = uniform(rng, 0.8, 2.5), uniform(rng, 0.03, 0.08)
    direction = along if rng.random() < 0.7 else ring
    side = np.cross([0.0, 0.0, 1.0], direction)
    c = (
        P
        + uniform(rng, -0.3, 0.9) * out_h
        + uniform(rng, -0.5, 0.5) * direction
        + uniform(rng, -0.3, 0.3) * side
    )
    c[2] = max(P[2] + uniform(rng, -0.3, 0.35), 0.3)
    return box_obstacle(
        f"rail_{i}", [length, cs, cs], c, float(np.arctan2(direction[1], direction[0]))
    )


def draw_scene(rng: np.random.Generator, name: str) -> tuple[Scene, dict[str, Any]]:
    """A random scene with one station (see the module docstring).

    Args:
        rng: The generator (consumed in a fixed order).
        name: The scene's name.

    Returns:
        ``(scene, info)``: the validated scene and a summary of what was drawn.
    """
    kind = KINDS[int(rng.choice(len(KINDS), p=KIND_PROBABILITIES))]
    draw = draw_part(rng, kind)
    st = _station_hull(rng, draw) if kind == "wigley_hull" else _station_flat(rng, draw)
    paint = draw_paint(rng)
    specular = [
        {
            "at": random_surface_point(rng, draw).tolist(),
            "size": [uniform(rng, 0.08, 0.3), uniform(rng, 0.08, 0.3)],
            "shape": "disk" if rng.random() < 0.5 else "rect",
        }
        for _ in range(int(rng.choice(3, p=[0.5, 0.3, 0.2])))
    ]
    part_yaw = uniform(rng, -np.pi, np.pi)
    T_cell_part = make_T(rpy_to_matrix([0.0, 0.0, part_yaw]), [0.0, 0.0, draw.z_cell])

    def to_cell(o: dict[str, Any]) -> dict[str, Any]:
        xyz = transform_points(T_cell_part, np.asarray(o["pose"]["xyz"])[None])[0]
        rpy = [0.0, 0.0, float(o["pose"]["rpy"][2]) + part_yaw]
        return {**o, "pose": {"xyz": xyz.tolist(), "rpy": rpy}}

    support = [to_cell(o) for o in draw.support]
    assert draw.surface is not None
    part_mesh = draw.surface.mesh.copy()
    part_mesh.apply_transform(T_cell_part)
    part_fcl = _fcl(part_mesh)
    base_cell = transform_points(T_cell_part, st.base[None])[0]
    ped = trimesh.creation.cylinder(
        radius=PEDESTAL_RADIUS_M, height=base_cell[2] + 0.25, sections=24
    )
    ped.apply_translation([base_cell[0], base_cell[1], 0.5 * (base_cell[2] + 0.25)])
    keep_off = [(part_mesh, part_fcl, PART_CLEARANCE_M), (ped, _fcl(ped), PEDESTAL_CLEARANCE_M)]
    keep_off += [(m, _fcl(m), 0.005) for m in map(_obstacle_mesh, support)]
    P = transform_points(T_cell_part, st.target[None])[0]
    out = base_cell - P
    out_h = np.array([out[0], out[1], 0.0]) / max(float(np.hypot(out[0], out[1])), 1e-9)
    along = np.array([-out_h[1], out_h[0], 0.0])
    table_top = None if draw.support_top is None else draw.z_cell + draw.support_top
    obstacles: list[dict[str, Any]] = []
    dropped = 0
    for i in range(int(rng.integers(0, 4))):
        for _ in range(10):
            o = _draw_obstacle(rng, i, P, out_h, along, table_top)
            mesh = _obstacle_mesh(o)
            if not any(_touches(mesh, m, f, c) for m, f, c in keep_off):
                obstacles.append(o)
                break
        else:
            dropped += 1
    data = {
        "name": name,
        "description": f"generated {kind}",
        "part": {
            "kind": kind,
            "params": draw.params,
            "pose": {"xyz": [0.0, 0.0, draw.z_cell], "rpy": [0.0, 0.0, part_yaw]},
            "paint_rgb": paint["paint_rgb"],
            "speckle": paint["speckle"],
            "glossy": paint["glossy"],
        },
        "holes": draw.holes,
        "specular": specular,
        "obstacles": support + obstacles,
        "floor": {"enabled": True, "z": 0.0, "size": 14.0},
        "stations": [
            {
                "name": "s0",
                "pose": {"xyz": st.base.tolist(), "rpy": [0.0, 0.0, st.yaw]},
                "look_at": st.target.tolist(),
                "distance": st.distance,
            }
        ],
        "camera": {"seed": int(rng.integers(2**31))},
    }
    info = {
        "kind": kind,
        "dark": paint["dark"],
        "glossy": paint["glossy"],
        "n_specular": len(specular),
        "n_holes": len(draw.holes),
        "support": [o["name"] for o in support],
        "obstacles": [o["name"].split("_")[0] for o in obstacles],
        "obstacles_dropped": dropped,
        "camera_distance_m": st.distance,
        **st.info,
    }
    return scene_from_dict(data), info


__all__ = ["PART_CLEARANCE_M", "PEDESTAL_CLEARANCE_M", "PEDESTAL_RADIUS_M", "draw_scene"]
