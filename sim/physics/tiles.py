"""A sliding window of box tiles that carries the probe's contact with the true surface.

MuJoCo's height-field collider tests each convex geom against triangular prisms with a
general convex solver; on coplanar prisms (any flat region: the CFRP plate, the holed
plate) it intermittently returns wrong contacts and the 50 N press chatters between 0 and
~90 N. Sphere-box contact is analytic and exact, so the probe face touches instead a
W × W window of thin boxes, one per height-field cell, each lying in the least-squares
plane through the cell's four sampled surface points (error ≤ κ·cell²/8 against the true
surface). Tiles are mocap bodies; each grid cell has a fixed slot ``(i mod W, j mod W)``,
so recentring the window moves only tiles far from the face and never disturbs a contact.
Cells with a missing corner (holes, beyond the part) get no tile.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from numpy.typing import NDArray

from backend.core.arrays import F64
from backend.core.transforms import invert_T, quat_wxyz_from_matrix, transform_points

from .surface import HeightField

#: Tile thickness [m]: thick enough that a proxy sphere never tunnels through.
TILE_THICKNESS_M = 0.004
#: Where unused tiles wait (base frame) [m].
PARKED = np.array([0.0, 0.0, -50.0])


class TileGrid:
    """Per-tile poses over a height field, in the base frame.

    A tile covers ``stride × stride`` height-field cells and lies in the least-squares plane
    through their ``(stride + 1)²`` samples (sag against the true surface ≈ κ·(stride·cell)²/8).

    Args:
        hf: The sampled height field.
        stride: Height-field cells per tile side.

    Attributes:
        centers: Box centres (R, C, 3) [m], R = (nrow-1) // stride, C = (ncol-1) // stride.
        quats: Box orientations (R, C, 4) wxyz; box z = outward normal.
        valid: (R, C) True where every sample under the tile met the surface.
        half_extents: Box half sizes (3,) [m].
        cell: Tile pitch (2,) along patch x, y [m].
    """

    def __init__(self, hf: HeightField, stride: int = 1) -> None:
        if stride < 1:
            raise ValueError(f"stride must be >= 1, got {stride}")
        h = hf.heights
        nrow, ncol = h.shape
        hx, hy = hf.half_size
        base = np.array([2 * hx / (ncol - 1), 2 * hy / (nrow - 1)])
        k = int(stride)
        nr, nc = (nrow - 1) // k, (ncol - 1) // k
        self.cell = base * k
        self.origin = np.array([-hx, -hy])
        self.T_base_patch = hf.T_base_patch
        # Samples under each tile: (R, C, k+1, k+1) [row, col].
        win = np.lib.stride_tricks.sliding_window_view(h, (k + 1, k + 1))[::k, ::k][:nr, :nc]
        off = np.arange(k + 1) - 0.5 * k  # sample offsets from the tile centre [cells]
        ssq = float(off @ off) * (k + 1)
        gx = np.einsum("rcij,j->rc", win, off) / ssq / base[0]
        gy = np.einsum("rcij,i->rc", win, off) / ssq / base[1]
        zc = win.mean(axis=(2, 3))
        n = np.stack([-gx, -gy, np.ones_like(gx)], axis=-1)
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
        x = np.stack([np.ones_like(gx), np.zeros_like(gx), gx], axis=-1)
        x /= np.linalg.norm(x, axis=-1, keepdims=True)
        y = np.cross(n, x)
        R_patch = np.stack([x, y, n], axis=-1)  # columns = box axes in the patch frame
        cols = self.origin[0] + (np.arange(nc) + 0.5) * self.cell[0]
        rows = self.origin[1] + (np.arange(nr) + 0.5) * self.cell[1]
        X, Y = np.meshgrid(cols, rows)
        top = np.stack([X, Y, zc], axis=-1)
        center_patch = top - 0.5 * TILE_THICKNESS_M * n
        R = hf.T_base_patch[:3, :3]
        self.centers = transform_points(hf.T_base_patch, center_patch.reshape(-1, 3)).reshape(
            center_patch.shape
        )
        self.quats = quat_wxyz_from_matrix(R @ R_patch)
        hit = np.lib.stride_tricks.sliding_window_view(hf.hit, (k + 1, k + 1))[::k, ::k]
        self.valid: NDArray[np.bool_] = np.asarray(hit[:nr, :nc].all(axis=(2, 3)))
        # Slightly oversized so tilted neighbours leave no gap at their seams.
        g = np.hypot(gx, gy)[self.valid]
        slope = float(np.sqrt(1.0 + g.max() ** 2)) if g.size else 1.0
        self.half_extents = np.array(
            [0.51 * self.cell[0] * slope, 0.51 * self.cell[1] * slope, 0.5 * TILE_THICKNESS_M]
        )
        self._T_patch_base = invert_T(hf.T_base_patch)
        # cell_of() in plain floats: (col, row) = floor((R_pbᵀ (p - t) - origin) / cell).
        R, t = hf.T_base_patch[:3, :3], hf.T_base_patch[:3, 3]
        ex, ey = R[:, 0] / self.cell[0], R[:, 1] / self.cell[1]
        self._ex = tuple(ex.tolist())
        self._ey = tuple(ey.tolist())
        self._off = (
            float(ex @ t + self.origin[0] / self.cell[0]),
            float(ey @ t + self.origin[1] / self.cell[1]),
        )

    def cell_of(self, p_base: F64) -> tuple[int, int]:
        """(row, col) of the cell under a base-frame point (may lie outside the grid)."""
        x, y, z = p_base.tolist()
        ax, ay, az = self._ex
        bx, by, bz = self._ey
        col = math.floor(ax * x + ay * y + az * z - self._off[0])
        row = math.floor(bx * x + by * y + bz * z - self._off[1])
        return row, col


class TileWindow:
    """W × W mocap tiles following the probe over a :class:`TileGrid`.

    Args:
        grid: Tile poses per cell.
        mocap_ids: Mocap index (W*W,) of each slot, slot = a*W + b for (row mod W, col mod W).
        width: W.
    """

    def __init__(self, grid: TileGrid, mocap_ids: NDArray[np.int64], width: int) -> None:
        self.grid = grid
        self.mocap_ids = mocap_ids
        self.width = width
        self._corner: tuple[int, int] | None = None
        a, b = np.divmod(np.arange(width * width), width)
        self._slot_a, self._slot_b = a, b

    def follow(self, data: mujoco.MjData, p_base: F64) -> None:
        """Centre the window on the cell under ``p_base`` (no-op if it did not change)."""
        r, c = self.grid.cell_of(p_base)
        W = self.width
        corner = (r - W // 2, c - W // 2)
        if corner == self._corner:
            return
        self._corner = corner
        rows = corner[0] + np.mod(self._slot_a - corner[0], W)
        cols = corner[1] + np.mod(self._slot_b - corner[1], W)
        nr, nc = self.grid.valid.shape
        inside = (rows >= 0) & (rows < nr) & (cols >= 0) & (cols < nc)
        rr, cc = np.clip(rows, 0, nr - 1), np.clip(cols, 0, nc - 1)
        use = inside & self.grid.valid[rr, cc]
        pos = np.where(use[:, None], self.grid.centers[rr, cc], PARKED)
        quat = np.where(use[:, None], self.grid.quats[rr, cc], np.array([1.0, 0, 0, 0]))
        data.mocap_pos[self.mocap_ids] = pos
        data.mocap_quat[self.mocap_ids] = quat

    def reset(self) -> None:
        """Forget the window position (the next :meth:`follow` rewrites every tile)."""
        self._corner = None
