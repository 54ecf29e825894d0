"""The planner's environment: what the capture saw plus a stated policy for what it did not.

Policy (docs/collision.md gives the reasons and the measured figures):

1. **Seen surface** — the capture's cloud — keeps the planner's margin (``margin_m``).
2. **Fixtures** of the station's cell description (boxes, cylinders, a table top, a
   platform) are solid and keep the margin too, seen or not.
3. **Shadow**: along every pixel's ray the space behind the observed depth is
   occupied; past the image's edges the surface is assumed to continue for a band
   (:class:`~backend.planning.freespace.FreeSpace`).
4. **Floor**: below the cell's floor, or else the lowest horizontal surface the camera
   saw at or below the mounting plane (a floor, or the table the robot stands on: it
   does not end at the image's edge), is solid.
5. **Out of view** (the rest): the robot's work zone, free by default; a cell may hold it
   occupied (``unseen="occupied"``), or only below the mounting plane
   (``below_mount="seen_only"``), where then only what the camera saw free is free.
6. **Known free** overrides 3–5: the volume the arm swept on its way to the capture
   configuration, the cell's declared free zones, and the robot's own zone (the base
   and shoulder links, whatever joint 1 does: they are never tested against 3–5).

Balls are tested with margin 0 against 3–5 (assumptions, not measurements, so no margin
is added to them) and with ``margin_m`` against 1–2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from backend.core.arrays import F64, Bool
from backend.perception import PixelCloud
from backend.robot import UR10E, RobotDescription, ToolCalibration

from .cell import CellDescription
from .collision import CollisionChecker
from .freespace import FreeSpace
from .knownfree import KnownFree, inverse_poses


@dataclass(frozen=True)
class Fixtures:
    """Known solid bodies: boxes and cylinders in the base frame.

    Attributes:
        box_inv: (B, 3, 4) base-to-box transforms.
        box_half: (B, 3) half sides [m].
        cyl_inv: (C, 3, 4) base-to-cylinder transforms (axis z).
        cyl_size: (C, 2) radius and half height [m].
    """

    box_inv: F64
    box_half: F64
    cyl_inv: F64
    cyl_size: F64

    @property
    def empty(self) -> bool:
        return not len(self.box_half) and not len(self.cyl_size)

    def within(self, x: F64, reach: F64) -> Bool:
        """(K,) True where a fixture comes within ``reach`` (K,) of points x (K, 3)."""
        out = np.zeros(x.shape[0], dtype=bool)
        for Ti, h in zip(self.box_inv, self.box_half, strict=True):
            loc = np.abs(x @ Ti[:, :3].T + Ti[:, 3])
            e = np.maximum(loc - h, 0.0)
            out |= np.einsum("ij,ij->i", e, e) <= reach * reach
        for Ti, (r, hz) in zip(self.cyl_inv, self.cyl_size, strict=True):
            loc = x @ Ti[:, :3].T + Ti[:, 3]
            er = np.maximum(np.hypot(loc[:, 0], loc[:, 1]) - r, 0.0)
            ez = np.maximum(np.abs(loc[:, 2]) - hz, 0.0)
            out |= er * er + ez * ez <= reach * reach
        return out


@dataclass(frozen=True)
class UnseenSpace:
    """The policy for space no cloud point describes (see the module docstring).

    Attributes:
        view: What the camera saw (None: nothing is seen free).
        known_free: Swept volume and declared free zones.
        fixtures: Declared solid bodies.
        fixture_margin_m: Margin to the fixtures [m].
        floor_z_m: Height of the floor in the base frame [m] (None: no floor known).
        mount_z_m: Height of the mounting plane [m].
        unseen_free: Whether space out of view is free (rule 5).
        below_mount_seen_only: Below the mounting plane only seen space is free.
        exempt_frames: Bodies of frames up to this index (the base, the shoulder) are
            never tested against rules 3–5 (the robot's own zone); −1: none.
        robot_zone_radius_m: The continuation of a seen surface past the image's edge
            does not enter the vertical cylinder of this radius about the base axis
            (the robot stands there, not the part) [m]; 0: off.
    """

    view: FreeSpace | None
    known_free: KnownFree
    fixtures: Fixtures
    fixture_margin_m: float
    floor_z_m: float | None = None
    mount_z_m: float = 0.0
    unseen_free: bool = True
    below_mount_seen_only: bool = False
    exempt_frames: int = 1
    robot_zone_radius_m: float = 0.0

    def hits(self, x: ArrayLike, radius: ArrayLike) -> Bool:
        """(...,) True where the ball (centre x (..., 3) base frame [m], radius (...,) [m])
        may reach space the policy holds occupied (conservative)."""
        X = np.asarray(x, dtype=np.float64)
        shape = X.shape[:-1]
        P = X.reshape(-1, 3)
        r = np.broadcast_to(np.asarray(radius, dtype=np.float64), shape).reshape(-1)
        occ = self._unseen(P, r)
        if not self.fixtures.empty:
            occ |= self.fixtures.within(P, r + self.fixture_margin_m)
        return occ.reshape(shape)

    def clear(self, x: ArrayLike, radius: ArrayLike, margin_m: float) -> Bool:
        """(...,) True where the ball grown by ``margin_m`` lies in front of every depth
        of the view and its continuation (so it holds no point of the view's cloud and
        no shadow), above the floor and clear of the fixtures by the margin.

        A fast certificate for the checker's first stages (False: look closer); it
        needs the view (without one nothing is clear).
        """
        X = np.asarray(x, dtype=np.float64)
        shape = X.shape[:-1]
        P = X.reshape(-1, 3)
        r = np.broadcast_to(np.asarray(radius, dtype=np.float64), shape).reshape(-1)
        if self.view is None:
            return np.zeros(shape, dtype=bool)
        image, band = self.view.shadow_parts(P, r + margin_m)
        ok = ~(image | (band & ~self._in_robot_zone(P, r + margin_m)))
        if self.floor_z_m is not None:
            ok &= P[:, 2] - r > self.floor_z_m
        if not self.fixtures.empty and ok.any():
            i = np.nonzero(ok)[0]
            ok[i] = ~self.fixtures.within(P[i], r[i] + margin_m)
        if (not self.unseen_free or self.below_mount_seen_only) and ok.any():
            # rule 5 holds out-of-view space occupied: only what is in view is clear
            i = np.nonzero(ok)[0]
            need = np.ones(i.size, dtype=bool)
            if self.unseen_free:
                need = P[i, 2] - r[i] < self.mount_z_m
            j = i[need]
            ok[j] = self.view.in_view(P[j], r[j]) | self.known_free.contains(P[j], r[j])
        return ok.reshape(shape)

    def _in_robot_zone(self, P: F64, r: F64) -> Bool:
        """(K,) True where balls lie wholly inside the vertical cylinder of
        ``robot_zone_radius_m`` about the base axis (no continuation reaches there)."""
        if self.robot_zone_radius_m <= 0:
            return np.zeros(P.shape[0], dtype=bool)
        return np.asarray(np.hypot(P[:, 0], P[:, 1]) + r <= self.robot_zone_radius_m)

    def _unseen(self, P: F64, r: F64) -> Bool:
        view = self.view
        low = P[:, 2] - r
        if view is not None:
            image, band = view.shadow_parts(P, r)
            occ = image | (band & ~self._in_robot_zone(P, r))
        else:
            occ = np.zeros(P.shape[0], dtype=bool)
        if self.floor_z_m is not None:
            occ |= low < self.floor_z_m
        # balls that are free only if seen free
        if not self.unseen_free:
            need = ~occ
        elif self.below_mount_seen_only:
            need = ~occ & (low < self.mount_z_m)
        else:
            need = None
        if need is not None:
            sel = np.nonzero(need)[0]
            if sel.size:
                occ[sel] = True if view is None else ~view.in_view(P[sel], r[sel])
        if not self.known_free.empty and occ.any():
            i = np.nonzero(occ)[0]
            occ[i] = ~self.known_free.contains(P[i], r[i])
        return occ


def seen_floor(cloud: PixelCloud, below_z_m: float, *, bin_m: float = 0.01) -> float | None:
    """Height [m] of the lowest horizontal surface of the cloud below ``below_z_m``.

    The lowest 1 cm height bin holding ≥ 0.5 % of the cloud (and ≥ 500 points) whose
    points spread over ≥ 0.3 m in x and in y; its height is the 99.5th percentile of
    those points' z plus 2 mm (the top of the measured surface). None if there is none.
    """
    z = cloud.points[:, 2]
    low = z < below_z_m
    if low.sum() < 500:
        return None
    zl = z[low]
    lo = float(zl.min())
    idx = np.floor((zl - lo) / bin_m).astype(np.int64)
    counts = np.bincount(idx)
    need = max(500, int(0.005 * z.size))
    for b in np.nonzero(counts >= need)[0]:
        sel = (idx >= b - 1) & (idx <= b + 1)
        pts = cloud.points[low][sel]
        spread = np.ptp(pts[:, :2], axis=0)
        if np.all(spread >= 0.3):
            return float(np.percentile(pts[:, 2], 99.5) + 0.002)
    return None


def unseen_space(
    cloud: PixelCloud | None,
    *,
    known_free_path: ArrayLike | None,
    cell: CellDescription | None,
    tool: ToolCalibration,
    robot: RobotDescription = UR10E,
    margin_m: float = 0.01,
) -> UnseenSpace:
    """The unseen-space policy of a capture (see the module docstring).

    Args:
        cloud: The capture's cloud with its depth image (None: no view).
        known_free_path: (M, 6) joint path the robot took to the capture [rad] (its
            last row the capture configuration), or None.
        cell: The station's cell description (None: the default one).
        tool: Tool calibration.
        robot: Arm description.
        margin_m: Margin to the cell's fixtures [m].
    """
    c = cell if cell is not None else CellDescription()
    known = KnownFree.build(
        path=known_free_path,
        tool=tool,
        robot=robot,
        boxes=c.boxes("free_zones"),
        cylinders=c.cylinders("free_zones"),
    )
    bT, bh = c.boxes("fixtures")
    cT, cs = c.cylinders("fixtures")
    fixtures = Fixtures(inverse_poses(bT), bh, inverse_poses(cT), cs)
    floor = c.floor_z_m
    if floor is None and cloud is not None:
        floor = seen_floor(cloud, c.mount_z_m + 0.02)
    return UnseenSpace(
        view=(
            FreeSpace.from_cloud(
                cloud,
                continuation_m=c.continuation_m,
                shell_m=c.continuation_shell_m if c.continuation_shell_m is not None else np.inf,
            )
            if cloud is not None
            else None
        ),
        known_free=known,
        fixtures=fixtures,
        fixture_margin_m=float(margin_m),
        floor_z_m=floor,
        mount_z_m=float(c.mount_z_m),
        unseen_free=c.unseen == "free",
        below_mount_seen_only=c.below_mount == "seen_only",
        exempt_frames=1 if c.robot_zone_free else -1,
        robot_zone_radius_m=c.robot_zone_radius_m if c.robot_zone_free else 0.0,
    )


def environment_checker(
    cloud: PixelCloud,
    *,
    known_free_path: F64 | None,
    cell: CellDescription | None,
    tool: ToolCalibration,
    robot: RobotDescription,
    margin_m: float,
    carve: bool = True,
) -> CollisionChecker:
    """The planner's collision checker for a capture.

    Args:
        cloud: The capture's cloud (base frame) with its depth image.
        known_free_path: (M, 6) joint path the robot took to the capture configuration
            [rad] (``Capture.joint_path_to_capture``; ``joint_positions[None]`` when only
            the capture configuration is known), or None.
        cell: The station's cell description, or None for the default.
        tool: Tool calibration.
        robot: Arm description.
        margin_m: Safety margin to seen surfaces and fixtures [m].
        carve: Apply the unseen-space policy; False: only the cloud is the environment.
    """
    unseen = (
        unseen_space(
            cloud,
            known_free_path=known_free_path,
            cell=cell,
            tool=tool,
            robot=robot,
            margin_m=margin_m,
        )
        if carve
        else None
    )
    return CollisionChecker(
        cloud.points,
        tool=tool,
        robot=robot,
        margin_m=margin_m,
        free_space=unseen,
        cloud_in_view=unseen is not None and unseen.view is not None,
    )
