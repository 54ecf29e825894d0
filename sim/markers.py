"""QR markers stuck on a part: generation (segno), placement and procedural texture.

A marker is a square of side ``size_m`` (quiet zone included) lying in the tangent
plane of the part at its centre. Its frame ``marker`` has z along the outward
surface normal, x along the code's module columns (left → right as read) and y
along the code's "up" (rows run along −y). A surface point is coloured by
projecting it orthogonally into that tangent plane and sampling the module
matrix, so no UV mapping is needed. The ground-truth corners are the symbol's
four outer corners (quiet zone excluded, as OpenCV reports them) lifted onto the
surface along the normal, which projects back exactly onto the planar corners.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import segno
from numpy.typing import NDArray

from backend.core.transforms import invert_T, transform_points

from .errors import SimError

DARK_ALBEDO = 0.04
LIGHT_ALBEDO = 0.92
QUIET_ZONE_MODULES = 4


@dataclass(frozen=True)
class QRMarker:
    """One QR code placed on a part.

    Attributes:
        payload: Text encoded in the code.
        T_part_marker: Marker frame (4, 4) in the part frame; origin at the code centre on
            the surface, z = outward normal.
        size_m: Side of the printed square including the quiet zone [m].
        modules: Module matrix (M, M) bool including the quiet zone; True = dark.
        corners_part: The symbol's outer corners (4, 3) on the surface in the part frame [m],
            ordered top-left, top-right, bottom-right, bottom-left as the code is read
            (OpenCV's order).
    """

    payload: str
    T_part_marker: NDArray[np.float64]
    size_m: float
    modules: NDArray[np.bool_]
    corners_part: NDArray[np.float64]

    @property
    def module_size_m(self) -> float:
        """Side of one module [m]."""
        return float(self.size_m) / int(self.modules.shape[0])

    @property
    def symbol_size_m(self) -> float:
        """Side of the code without its quiet zone [m]."""
        return self.module_size_m * (int(self.modules.shape[0]) - 2 * QUIET_ZONE_MODULES)


def qr_modules(payload: str) -> NDArray[np.bool_]:
    """Module matrix (M, M) of a full (not micro) QR code with its 4-module quiet zone.

    Args:
        payload: Text to encode.

    Raises:
        SimError: If the payload is empty.
    """
    if not payload:
        raise SimError("marker payload must be a non-empty string", field="payload")
    qr = segno.make_qr(payload, error="m")
    core = np.asarray(qr.matrix, dtype=bool)
    return np.pad(core, QUIET_ZONE_MODULES, constant_values=False)


def planar_corners(size_m: float, n_modules: int) -> NDArray[np.float64]:
    """Symbol corners (4, 2) in the marker tangent plane [m], OpenCV order (TL, TR, BR, BL)."""
    a = 0.5 * size_m * (n_modules - 2 * QUIET_ZONE_MODULES) / n_modules
    return np.array([[-a, a], [a, a], [a, -a], [-a, -a]])


def marker_albedo(
    marker: QRMarker, points_part: NDArray[np.float64], *, max_offset_m: float = 0.03
) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """Sample the marker's texture at surface points.

    Args:
        marker: The marker.
        points_part: Surface points (N, 3) in the part frame [m].
        max_offset_m: Points further than this from the marker's tangent plane are not on it
            (keeps a code from showing through on the far side of a part).

    Returns:
        ``(on_marker (N,) bool, grey (N,) float in [0, 1])``; grey is only meaningful where
        ``on_marker``.
    """
    n = marker.modules.shape[0]
    half = 0.5 * marker.size_m
    # Cheap axis-aligned pre-filter so only points near the code are transformed.
    reach = half * np.sqrt(2.0) + max_offset_m
    c = marker.T_part_marker[:3, 3]
    idx = np.flatnonzero(np.abs(points_part[:, 0] - c[0]) <= reach)
    for axis in (1, 2):
        idx = idx[np.abs(points_part[idx, axis] - c[axis]) <= reach]
    p = transform_points(invert_T(marker.T_part_marker), points_part[idx])  # a few k points
    col = np.floor((p[:, 0] + half) / marker.module_size_m).astype(np.int64)
    row = np.floor((half - p[:, 1]) / marker.module_size_m).astype(np.int64)
    inside = (col >= 0) & (col < n) & (row >= 0) & (row < n) & (np.abs(p[:, 2]) < max_offset_m)
    dark = marker.modules[np.clip(row, 0, n - 1), np.clip(col, 0, n - 1)]
    on = np.zeros(len(points_part), dtype=bool)
    on[idx] = inside
    grey = np.full(len(points_part), LIGHT_ALBEDO)
    grey[idx[inside & dark]] = DARK_ALBEDO
    return on, grey


def tangent_frame(
    point: NDArray[np.float64],
    normal: NDArray[np.float64],
    *,
    up_hint: NDArray[np.float64] | None = None,
    rotation_rad: float = 0.0,
) -> NDArray[np.float64]:
    """Frame (4, 4) at a surface point: z = normal, y = ``up_hint`` projected into the tangent plane.

    Args:
        point: Origin (3,) [m].
        normal: Outward unit normal (3,).
        up_hint: Direction that should be "up" (+y) in the plane; defaults to +z of the
            parent frame, or +x where the normal is (nearly) parallel to z.
        rotation_rad: Extra in-plane rotation about z (counter-clockwise seen from outside).
    """
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    up = np.array([0.0, 0.0, 1.0]) if up_hint is None else np.asarray(up_hint, dtype=np.float64)
    y = up - np.dot(up, n) * n
    if np.linalg.norm(y) < 1e-6:
        alt = np.array([1.0, 0.0, 0.0])
        y = alt - np.dot(alt, n) * n
    y /= np.linalg.norm(y)
    x = np.cross(y, n)
    c, s = np.cos(rotation_rad), np.sin(rotation_rad)
    x, y = c * x + s * y, -s * x + c * y
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, n, point
    return T
