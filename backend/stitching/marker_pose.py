"""The pose of a square code in the camera frame from one RGB-D capture (SPEC §5.10).

The marker frame: origin at the code's centre, x from the top-left toward the top-right
corner, y from the top-left toward the bottom-left corner, z = x × y (into the surface,
away from a camera that reads the code). Corners are the module grid's outer corners in
the order top-left, top-right, bottom-right, bottom-left (``backend.perception.markers``).

Two estimators:

- :func:`pose_pnp`: the corners and the code's known size, IPPE for a square (Eq. 5.9),
  the solution of smaller reprojection error; the baseline.
- :func:`pose_plane`: the plane's normal from the depth inside the code (a depth-scale
  bias scales the cloud about the camera centre, which leaves normals as they are), the
  corners' rays cut with that plane at the range where the code has its known size, and
  the in-plane rotation and position by fitting the known square to the four cuts.
  Range and position come from the image and the code size, orientation from many depth
  points: neither depends on the depth scale.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from backend.core.arrays import F64

from .errors import MarkerPoseError

MIN_PLANE_POINTS = 50
"""Depth points inside a code needed to fit its plane."""
PLANE_INLIER_M = 0.003
"""A depth point is on the code's plane within this distance [m] (robust refit)."""


@dataclass(frozen=True)
class MarkerPose:
    """A code's pose in the camera frame.

    Attributes:
        T_camera_marker: (4, 4) pose of the marker frame in the optical camera frame.
        reprojection_px: RMS distance [px] of the projected model corners from the
            measured ones.
        method: ``"pnp"`` or ``"plane"``.
    """

    T_camera_marker: F64
    reprojection_px: float
    method: str


def marker_corners(size_m: float) -> F64:
    """(4, 3) corners of a code of side ``size_m`` [m] in its own frame (TL, TR, BR, BL)."""
    h = 0.5 * float(size_m)
    return np.array([[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]])


def _check(corners_px: F64, K: F64, size_m: float) -> tuple[F64, F64]:
    c = np.asarray(corners_px, dtype=np.float64)
    k = np.asarray(K, dtype=np.float64)
    if c.shape != (4, 2) or not np.all(np.isfinite(c)):
        raise MarkerPoseError(f"corners must be 4 finite (u, v) [px], got shape {c.shape}")
    if k.shape != (3, 3) or not np.all(np.isfinite(k)) or k[0, 0] <= 0 or k[1, 1] <= 0:
        raise MarkerPoseError("K must be a finite 3x3 camera matrix with positive focal lengths")
    if not np.isfinite(size_m) or size_m <= 0:
        raise MarkerPoseError(f"the code size must be > 0 m, got {size_m}")
    return c, k


def reprojection_rms(T_camera_marker: F64, corners_px: F64, K: F64, size_m: float) -> float:
    """RMS distance [px] between the projected model corners and ``corners_px`` (4, 2)."""
    p = marker_corners(size_m) @ T_camera_marker[:3, :3].T + T_camera_marker[:3, 3]
    uvw = p @ np.asarray(K, dtype=np.float64).T
    uv = uvw[:, :2] / uvw[:, 2:3]
    return float(np.sqrt(np.mean(np.sum((uv - corners_px) ** 2, axis=1))))


def pose_pnp(corners_px: F64, K: F64, size_m: float) -> MarkerPose:
    """The code's pose from its corners and size alone (IPPE-square, Eq. 5.9).

    Raises:
        MarkerPoseError: Malformed input, or no solution in front of the camera.
    """
    import cv2

    c, k = _check(corners_px, K, size_m)
    # IPPE-square wants the corners in the order (−h, h), (h, h), (h, −h), (−h, −h):
    # bottom-left, bottom-right, top-right, top-left of this frame.
    order = [3, 2, 1, 0]
    n, rvecs, tvecs, _ = cv2.solvePnPGeneric(
        marker_corners(size_m)[order], c[order], k, None, flags=cv2.SOLVEPNP_IPPE_SQUARE
    )
    best: MarkerPose | None = None
    for rvec, tvec in zip(rvecs[:n], tvecs[:n], strict=True):
        T = np.eye(4)
        T[:3, :3] = cv2.Rodrigues(rvec)[0]
        T[:3, 3] = np.asarray(tvec, dtype=np.float64).reshape(3)
        if T[2, 3] <= 0:
            continue
        err = reprojection_rms(T, c, k, size_m)
        if best is None or err < best.reprojection_px:
            best = MarkerPose(T, err, "pnp")
    if best is None:
        raise MarkerPoseError("no pose of the code lies in front of the camera")
    return best


def _rays(corners_px: F64, K: F64) -> F64:
    """(4, 3) rays through the corners (z = 1) in the camera frame."""
    uv1 = np.column_stack([corners_px, np.ones(len(corners_px))])
    return np.asarray(uv1 @ np.linalg.inv(K).T, dtype=np.float64)


def _plane_normal(corners_px: F64, depth_m: F64, K: F64) -> F64:
    """Unit normal (3,) of the depth inside the code, pointing away from the camera."""
    import cv2

    H, W = depth_m.shape
    centre = corners_px.mean(axis=0)
    inner = centre + 0.85 * (corners_px - centre)  # keep clear of the code's edge
    mask = np.zeros((H, W), dtype=np.uint8)
    cv2.fillConvexPoly(mask, np.round(inner).astype(np.int32), 1)
    v, u = np.nonzero(mask & (np.isfinite(depth_m) & (depth_m > 0)).astype(np.uint8))
    if len(u) < MIN_PLANE_POINTS:
        raise MarkerPoseError(
            f"only {len(u)} depth points inside the code; {MIN_PLANE_POINTS} are needed"
        )
    z = depth_m[v, u]
    pts = np.column_stack([u, v, np.ones_like(u)]) @ np.linalg.inv(K).T * z[:, None]
    keep = np.ones(len(pts), dtype=bool)
    normal = np.zeros(3)
    for _ in range(3):  # total least squares, then refit on the points near the plane
        sel = pts[keep]
        mean = sel.mean(axis=0)
        normal = np.linalg.svd(sel - mean, full_matrices=False)[2][2]
        dist = np.abs((pts - mean) @ normal)
        new = dist < max(PLANE_INLIER_M, 2.5 * float(np.median(dist)))
        if new.sum() < MIN_PLANE_POINTS or np.array_equal(new, keep):
            break
        keep = new
    return normal if normal[2] > 0 else -normal


def pose_plane(
    corners_px: F64, depth_m: NDArray[np.floating[Any]], K: F64, size_m: float
) -> MarkerPose:
    """The code's pose from the depth plane's normal, the corners and the code size.

    Args:
        corners_px: (4, 2) corners (TL, TR, BR, BL) [px].
        depth_m: (H, W) depth aligned with the colour image [m] (NaN or 0: no depth).
        K: (3, 3) camera matrix [px].
        size_m: Side of the code's module grid [m].

    Raises:
        MarkerPoseError: Malformed input, too little depth on the code, or a plane seen
            edge-on.
    """
    c, k = _check(corners_px, K, size_m)
    depth = np.asarray(depth_m, dtype=np.float64)
    n = _plane_normal(c, depth, k)
    rays = _rays(c, k)
    facing = rays @ n
    if np.any(facing <= 1e-6):
        raise MarkerPoseError("the code's plane is seen edge-on: no pose from its depth")
    # Cut the rays with the plane n·x = 1, then scale so the sides have the known length.
    cut = rays / facing[:, None]
    sides = np.linalg.norm(np.roll(cut, -1, axis=0) - cut, axis=1)
    cut *= float(size_m) / float(sides.mean())
    # Fit the model square in the plane (Kabsch, rotation about n only by construction).
    model = marker_corners(size_m)
    mc, cc = model.mean(axis=0), cut.mean(axis=0)
    U, _, Vt = np.linalg.svd((cut - cc).T @ (model - mc))
    d = np.sign(np.linalg.det(U @ Vt))
    R = U @ np.diag([1.0, 1.0, d]) @ Vt
    # Keep the plane's normal from depth exactly: z of the marker is n.
    x = R[:, 0] - (R[:, 0] @ n) * n
    x /= np.linalg.norm(x)
    R = np.column_stack([x, np.cross(n, x), n])
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = cc - R @ mc
    return MarkerPose(T, reprojection_rms(T, c, k, size_m), "plane")
