"""Where the robot takes a station's capture from: the view, the IK branch, the motion.

:func:`reachable_camera_pose` searches views of a target on the part (along the surface
normal, tilted toward the base, rolled about the optical axis) for one the UR10e reaches
(analytic IK of ``T_base_flange = T_base_camera · inv(T_flange_camera)``, FK back),
preferring elbow-up, well-conditioned, upright solutions near a reference configuration
and, with a :class:`sim.configuration_check.ConfigurationCheck`, free of collisions.
:func:`capture_motion` does this for a station's default (or given) view, starting from
the station's home, and adds the joint path from home (:mod:`sim.capture_path`).
"""

from __future__ import annotations

import weakref
from collections.abc import Sequence
from typing import Any, cast

import numpy as np
import trimesh
from numpy.typing import NDArray

from backend.core.arrays import F64
from backend.core.transforms import invert_T, look_at, so3_exp, transform_points

from .capture_path import free_home, home_configuration, joint_path_to
from .configuration_check import ConfigurationCheck, station_check
from .errors import SimError
from .world import World

Q_REF = np.array([np.pi, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0])
"""Default reference configuration (elbow up, arm toward base +x) for choosing an IK branch."""
_WELL_CONDITIONED = np.radians(10.0)
"""Elbow and wrist angles preferred at least this far from their singularities [rad]."""


def default_target(world: World, station: int) -> tuple[F64, F64]:
    """The default view of a station: target point and outward normal (3,) in its base frame.

    The station's ``look_at`` (part frame) snapped onto the surface, or else the surface
    point nearest to 0.5 m above the base.
    """
    st = world.scene.stations[station]
    T_base_part = world.T_base_cell(station) @ world.T_cell_part
    if st.look_at is not None:
        T = world.part.frame_at(st.look_at)
        return transform_points(T_base_part, T[:3, 3][None])[0], T_base_part[:3, :3] @ T[:3, 2]
    return surface_near(world, station, np.array([0.0, 0.0, 0.5]))


def surface_near(world: World, station: int, p_base: F64) -> tuple[F64, F64]:
    """Closest point of the part surface to ``p_base`` and the face normal there (base frame)."""
    mesh = world.part_mesh_in_base(station)
    # trimesh.proximity has no type hints
    proximity = cast(Any, trimesh.proximity)
    pts, _, tri = proximity.closest_point(mesh, np.asarray(p_base, dtype=np.float64)[None])
    return pts[0], mesh.face_normals[tri[0]]


def elbow_up(q: F64) -> NDArray[np.bool_]:
    """(N,) True where the elbow lies above the shoulder–wrist line (configurations (N, 6))."""
    from backend.robot import link_poses

    L = link_poses(np.asarray(q, dtype=np.float64).reshape(-1, 6))
    sh, el, wr = L[:, 2, :3, 3], L[:, 3, :3, 3], L[:, 4, :3, 3]
    d = wr - sh
    t = np.einsum("ni,ni->n", el - sh, d) / np.maximum(np.einsum("ni,ni->n", d, d), 1e-12)
    return np.asarray(el[:, 2] > sh[:, 2] + t * d[:, 2])


TILTS_DEG = (0.0, 10.0, 20.0, 30.0, 40.0, -10.0, -20.0)
"""View tilts toward the base tried, in order [deg] (0: along the surface normal)."""
ROLLS_DEG = (0.0, 30.0, -30.0, 60.0, -60.0, 90.0, -90.0, 180.0)
"""Camera rolls about the optical axis tried for each tilt, in order [deg] (0: upright)."""
VIEWS = len(TILTS_DEG) * len(ROLLS_DEG)
"""Views :func:`reachable_camera_pose` tries; view ``i`` has tilt ``i // len(ROLLS_DEG)``."""


def reachable_camera_pose(
    target_base: F64,
    normal_base: F64,
    distance_m: float,
    T_flange_camera: F64,
    *,
    q_ref: F64 = Q_REF,
    check: ConfigurationCheck | None = None,
    view_first: bool = False,
    views: Sequence[int] | None = None,
) -> tuple[F64, F64, F64]:
    """A camera pose looking at a target that the UR10e reaches, with its configuration.

    Views along the normal first, then tilted toward the base and rolled about the optical
    axis. Every non-singular IK solution of every view (each joint in the wrap nearest
    ``q_ref`` within the joint ranges) is a candidate; the first free of collision is
    taken in this order: elbow-up and well-conditioned (elbow and wrist at least 10° from
    their singularities), elbow-up, well-conditioned, the rest; then an image within 60°
    of upright (camera roll) before a sideways or inverted one; then the nearest to
    ``q_ref``; then the earlier view. With ``view_first`` the view's order comes first
    (face-on and upright before tilted or rolled, as a code shot for stitching wants:
    views of one code from two stations then differ little, and a hand-eye error
    cancels from their link), then the tier, then the distance to ``q_ref``.

    Args:
        target_base: Point (3,) to look at, base frame [m].
        normal_base: Outward surface normal (3,) there.
        distance_m: Camera stand-off from the target [m].
        T_flange_camera: Camera optical frame on the flange (4, 4).
        q_ref: Reference configuration for the choice among IK branches and wraps.
        check: Exact collision test (self, part and obstacles); None skips it.
        view_first: Rank by the view before the configuration (see above).
        views: Only these views (indices into the tilt × roll order, ``VIEWS`` of them);
            None: all.

    Returns:
        ``(T_base_camera, T_base_flange, q)`` with ``fk(q) · T_flange_camera == T_base_camera``
        and ``q`` within the joint ranges.

    Raises:
        SimError: If no tried view is reachable (collision-free when ``check`` is given).
    """
    from backend.robot import fk, ik_flange, nearest_solution

    n = np.asarray(normal_base, dtype=np.float64)
    n = n / np.linalg.norm(n)
    to_base = -np.asarray(target_base, dtype=np.float64)
    to_base /= np.linalg.norm(to_base)
    axis = np.cross(n, to_base)
    axis = axis / np.linalg.norm(axis) if np.linalg.norm(axis) > 1e-9 else np.array([0, 0, 1.0])
    candidates = []
    rolls = np.radians(ROLLS_DEG)
    for tilt in np.radians(TILTS_DEG):
        view = so3_exp(axis * tilt) @ n
        eye = target_base + distance_m * view
        for roll in rolls:
            T_cam = look_at(eye, target_base)
            T_cam[:3, :3] = T_cam[:3, :3] @ so3_exp(np.array([0.0, 0.0, roll]))
            candidates.append(T_cam)
    T_cams = np.stack(candidates)
    res = ik_flange(T_cams @ invert_T(T_flange_camera))
    usable = res.valid & ~res.singular
    if views is not None:
        allowed = np.zeros(len(T_cams), dtype=bool)
        allowed[np.asarray(list(views), dtype=np.int64)] = True
        usable &= allowed[:, None]
    view_i, branch = np.nonzero(usable)
    ref = np.asarray(q_ref, dtype=np.float64)
    sols = nearest_solution(res.q[view_i, branch][:, None, :], ref)  # each branch on its own
    keep = np.all(np.isfinite(sols), axis=1)
    view_i, sols = view_i[keep], sols[keep]
    if len(sols):
        well = np.all(np.abs(np.sin(sols[:, [2, 4]])) >= np.sin(_WELL_CONDITIONED), axis=1)
        up = elbow_up(sols)
        tier = np.where(up, 0, 2) + np.where(well, 0, 1)
        sideways = np.abs(rolls[view_i % len(rolls)]) > np.radians(60.0) + 1e-9
        dist = np.linalg.norm(sols - ref, axis=1)
        if view_first:
            order = np.lexsort((dist, tier, view_i))
        else:
            order = np.lexsort((view_i, dist, sideways, tier))
        for s in range(0, len(order), 16):  # checked in rank order, a few at a time
            idx = order[s : s + 16]
            free = np.ones(len(idx), dtype=bool) if check is None else check.free_many(sols[idx])
            if free.any():
                k = int(idx[int(np.argmax(free))])
                q = sols[k]
                T_flange = fk(q)[0]
                T_cam = T_flange @ T_flange_camera
                if not np.allclose(T_cam, T_cams[view_i[k]], atol=1e-9):
                    raise SimError("IK and FK disagree on the camera pose")  # a kinematics bug
                return T_cam, T_flange, q
    raise SimError(
        f"no reachable{' collision-free' if check is not None else ''} camera pose at "
        f"{distance_m:.2f} m from target {np.round(target_base, 3)}",
        field="look_at",
    )


def station_configuration(
    world: World,
    station: int,
    *,
    look_at: F64 | None = None,
    distance: float | None = None,
    tool: str = "cw_probe",
) -> tuple[F64, F64, F64]:
    """The camera pose, flange pose and collision-free configuration of a station capture.

    Args:
        world: The built scene.
        station: Station index.
        look_at: Target (3,) in the station's base frame [m]; default: the station's view.
        distance: Camera stand-off [m]; default: the station's ``distance``.
        tool: Tool calibration name.

    Returns:
        ``(T_base_camera, T_base_flange, q)``, see :func:`reachable_camera_pose` (the
        reference configuration is the station's home).
    """
    return capture_motion(
        world, station, look_at=look_at, distance=distance, tool=tool, with_path=False
    )[:3]


def capture_motion(
    world: World,
    station: int,
    *,
    look_at: F64 | None,
    distance: float | None,
    tool: str,
    with_path: bool = True,
    view_first: bool = False,
    views: Sequence[int] | None = None,
) -> tuple[F64, F64, F64, F64 | None]:
    """A station capture's poses, configuration and the joint path from the home to it.

    The reference configuration of the IK choice is the station's free home
    (:func:`sim.capture_path.free_home`, else the default home); the check is the
    station's exact one with the pre-filter (:func:`sim.configuration_check.station_check`).
    A ``look_at`` farther than 5 cm from the part is viewed from the base's side.

    Args:
        world: The built scene.
        station: Station index.
        look_at: Target (3,) in the station's base frame [m]; None: the station's view.
        distance: Camera stand-off [m]; None: the station's ``distance``.
        tool: Tool calibration name.
        with_path: Also plan the joint path from the home (else the path is None).
        view_first: Prefer the face-on, upright view over a nearer configuration
            (:func:`reachable_camera_pose`).
        views: Only these views (:func:`reachable_camera_pose`).

    Returns:
        ``(T_base_camera (4, 4), T_base_flange (4, 4), q (6,) [rad], path)``: path is the
        joint polyline (M, 6) from the home to ``q``, or ``q`` alone (1, 6) when there is
        no free home or no path was found.
    """
    from backend.robot import load_tool_calibration

    k = station
    cal = load_tool_calibration(tool)
    if look_at is None:
        target, normal = default_target(world, k)
    else:
        target = np.asarray(look_at, dtype=np.float64)
        p, normal = surface_near(world, k, target)
        if np.linalg.norm(p - target) > 0.05:  # not on the part: look from the base's side
            normal = -target / np.linalg.norm(target)
    dist = world.scene.stations[k].distance if distance is None else float(distance)
    check = station_check(world, k, tool=tool)
    home = free_home(check, target)
    ref = home_configuration(target) if home is None else home
    T_cam, T_flange, q = reachable_camera_pose(
        target,
        normal,
        dist,
        cal.T_flange_camera,
        q_ref=ref,
        check=check,
        view_first=view_first,
        views=views,
    )
    if not with_path:
        return T_cam, T_flange, q, None
    path = None if home is None else joint_path_to(check, home, q)
    return T_cam, T_flange, q, (q[None].copy() if path is None else path)


def marker_center(world: World, station: int | str, payload: str) -> F64:
    """Centre (3,) of the code with ``payload`` in the station's base frame [m]."""
    k = world.scene.station_index(station)
    for m in world.markers_in_base(k):
        if m.payload == payload:
            return np.asarray(m.corners_cell.mean(axis=0))
    known = ", ".join(repr(m.payload) for m in world.markers) or "none"
    raise SimError(
        f"scene {world.scene.name!r} has no code {payload!r} (its codes: {known})",
        field="marker",
    )


def shared_view(
    world: World,
    stations: Sequence[int],
    payload: str,
    distance: float,
    tool: str = "cw_probe",
    *,
    aim_sigma_m: float = 0.0,
    samples: int = 6,
) -> int | None:
    """The face-on view (:func:`reachable_camera_pose` order) of the code ``payload`` that all
    of ``stations`` reach free of collision most surely, or None. Cached per world.

    A view is a tilt toward the base and a roll about the optical axis; only the face-on
    views (tilt 0) have the same orientation to the code from stations in different places.
    A shot aims where the work-area capture put the code, ``aim_sigma_m`` off: each view is
    tried at the code's centre and at ``samples - 1`` seeded aim points around it, and the
    one that the worst station reaches at the most of them wins (the earlier view on a tie).
    """
    from backend.robot import load_tool_calibration

    key = (tuple(stations), payload, float(distance), tool, float(aim_sigma_m), int(samples))
    cache = _SHARED_VIEWS.setdefault(world, {})
    if key in cache:
        return cache[key]
    cal = load_tool_calibration(tool)
    offsets = np.zeros((1, 3))
    if aim_sigma_m > 0:
        spread = np.random.default_rng(0x5A7E).normal(size=(samples - 1, 3)) * aim_sigma_m
        offsets = np.vstack([offsets, spread])
    aims = []
    for k in stations:
        centre = marker_center(world, k, payload)
        check = station_check(world, k, tool=tool)
        for off in offsets:
            target = centre + off
            aims.append((k, target, surface_near(world, k, target)[1], check))
    score = np.zeros(len(ROLLS_DEG))
    for view in range(len(ROLLS_DEG)):  # tilt 0 only
        hits: dict[int, list[bool]] = {k: [] for k in stations}
        for k, target, normal, check in aims:
            try:
                reachable_camera_pose(
                    target,
                    normal,
                    distance,
                    cal.T_flange_camera,
                    q_ref=home_configuration(target),
                    check=check,
                    view_first=True,
                    views=[view],
                )
                hits[k].append(True)
            except SimError:
                hits[k].append(False)
        score[view] = min(float(np.mean(h)) for h in hits.values())
    found = int(np.argmax(score)) if score.max() > 0 else None
    cache[key] = found
    return found


def nearest_rolls(view: int) -> list[int]:
    """The face-on views, ``view`` first, then by how far their roll is from its roll."""
    rolls = np.radians(ROLLS_DEG)
    diff = np.abs(np.angle(np.exp(1j * (rolls - rolls[view]))))
    return [int(v) for v in np.argsort(diff, kind="stable")]


_SHARED_VIEWS: weakref.WeakKeyDictionary[
    World, dict[tuple[tuple[int, ...], str, float, str, float, int], int | None]
] = weakref.WeakKeyDictionary()
"""Shared views found per world (a plain class: hashed by identity, weakly held)."""


__all__ = [
    "Q_REF",
    "VIEWS",
    "capture_motion",
    "default_target",
    "elbow_up",
    "marker_center",
    "nearest_rolls",
    "reachable_camera_pose",
    "shared_view",
    "station_configuration",
    "surface_near",
]
