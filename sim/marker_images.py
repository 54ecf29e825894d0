"""Synthetic images of QR codes with exact ground truth, for the decoders and pose estimators.

- :func:`code_under_homography`: a code on a light card warped by a random homography onto
  a blurred random background (thesis Fig. 5.4's corner-error experiment), rendered 4×
  supersampled and area-averaged (anti-aliased edges), blurred and noised; the truth is the
  module grid's corners [px].
- :func:`code_plane_view`: the corners and the depth image of a code of known size at a
  random pose about 0.5 m in front of a pinhole camera, with corner noise, per-pixel depth
  noise and a depth-scale bias; the truth is the pose.

Pixel centres are at integer coordinates, as in the capture format.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from backend.core.arrays import F64
from backend.stitching import marker_corners

SUPERSAMPLE = 4
"""Rendering resolution over the output's, per axis."""


@dataclass(frozen=True)
class CodeImage:
    """A rendered code and its truth.

    Attributes:
        image: (H, W) uint8 grey image.
        corners_px: (4, 2) true corners (TL, TR, BR, BL) of the module grid [px].
        payload: The encoded text.
    """

    image: NDArray[np.uint8]
    corners_px: F64
    payload: str


def _grid_corners(code: NDArray[np.uint8]) -> F64:
    """(4, 2) outer corners of the module grid of an encoder image (1 px per module)."""
    ys, xs = np.nonzero(code < 128)
    x0, y0, x1, y1 = xs.min(), ys.min(), xs.max() + 1, ys.max() + 1
    # module (i, j) is centred on (j, i): its outer edge lies half a pixel out
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64) - 0.5


def code_under_homography(
    rng: np.random.Generator,
    payload: str,
    *,
    width: int = 640,
    height: int = 480,
    side_px: tuple[float, float] = (90.0, 260.0),
    perspective: float = 0.08,
) -> CodeImage:
    """A code at a random place, size, rotation and perspective (see the module).

    Args:
        rng: Randomness.
        payload: Text to encode.
        width: Image width [px].
        height: Image height [px].
        side_px: Range of the code's side [px].
        perspective: Std of each corner's displacement, as a share of the side.
    """
    ss = SUPERSAMPLE
    code = np.asarray(cv2.QRCodeEncoder.create().encode(payload), dtype=np.uint8)
    grid = _grid_corners(code)
    side = rng.uniform(*side_px)
    centre = np.array([rng.uniform(0.3, 0.7) * width, rng.uniform(0.3, 0.7) * height])
    a = rng.uniform(0, 2 * np.pi)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    square = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * side / 2 @ rot.T
    quad = centre + square + rng.normal(0, perspective * side, (4, 2))
    H = cv2.getPerspectiveTransform(
        grid.astype(np.float32), (quad * ss + (ss - 1) / 2).astype(np.float32)
    )
    size = (width * ss, height * ss)
    background = cv2.GaussianBlur(
        rng.uniform(40, 200) + rng.normal(0, 20, (height * ss, width * ss)), (0, 0), 6
    )
    card = np.where(code < 128, rng.uniform(10, 50), rng.uniform(180, 240)).astype(np.float32)
    on_card = cv2.warpPerspective(np.ones_like(card), H, size, flags=cv2.INTER_NEAREST) > 0
    warped = cv2.warpPerspective(card, H, size, flags=cv2.INTER_NEAREST)
    hi = np.where(on_card, warped, background)
    low = cv2.resize(hi, (width, height), interpolation=cv2.INTER_AREA)
    low = cv2.GaussianBlur(low, (0, 0), rng.uniform(0.3, 0.8))
    low = low + rng.normal(0, rng.uniform(1, 4), low.shape)
    return CodeImage(np.clip(low, 0, 255).astype(np.uint8), quad, payload)


@dataclass(frozen=True)
class CodeView:
    """What a camera measures of a code at a known pose.

    Attributes:
        T_camera_marker: (4, 4) true pose (marker frame of ``backend.stitching``).
        corners_px: (4, 2) measured corners (TL, TR, BR, BL) [px], noise added.
        depth_m: (H, W) measured depth of the code's plane [m] (NaN off the code).
    """

    T_camera_marker: F64
    corners_px: F64
    depth_m: F64


def code_plane_view(
    rng: np.random.Generator,
    K: F64,
    size_m: float,
    *,
    width: int = 1280,
    height: int = 720,
    distance_m: tuple[float, float] = (0.45, 0.55),
    max_tilt_deg: float = 25.0,
    corner_px: float = 0.15,
    depth_noise_m: float = 0.0008,
    depth_bias: float = 0.005,
) -> CodeView:
    """A code tilted up to ``max_tilt_deg`` and turned anywhere about its normal, its
    centre within 8 cm of the optical axis at ``distance_m``; Gaussian corner noise [px],
    per-pixel depth noise [m] and a depth-scale bias (depth × (1 + bias))."""
    axis = np.r_[rng.normal(size=2), 0.0]
    tilt_rad = np.radians(rng.uniform(0, max_tilt_deg))
    tilt = cv2.Rodrigues(axis / np.linalg.norm(axis) * tilt_rad)[0]
    spin = cv2.Rodrigues(np.array([0.0, 0.0, rng.uniform(0, 2 * np.pi)]))[0]
    T = np.eye(4)
    T[:3, :3] = tilt @ spin
    T[:3, 3] = [rng.uniform(-0.08, 0.08), rng.uniform(-0.08, 0.08), rng.uniform(*distance_m)]
    P = marker_corners(size_m) @ T[:3, :3].T + T[:3, 3]
    uv = P @ np.asarray(K).T
    uv = uv[:, :2] / uv[:, 2:]
    v, u = np.mgrid[0:height, 0:width]
    rays = np.stack([u, v, np.ones_like(u)], axis=-1) @ np.linalg.inv(K).T
    n = T[:3, 2]
    depth = (n @ T[:3, 3]) / (rays @ n) * (1 + depth_bias)
    depth = depth + rng.normal(0, depth_noise_m, (height, width))
    inside = np.zeros((height, width), dtype=np.uint8)
    cv2.fillConvexPoly(inside, np.round(uv).astype(np.int32), 1)
    depth[inside == 0] = np.nan
    return CodeView(T, uv + rng.normal(0, corner_px, uv.shape), depth)
