"""Pure geometry of the 3D page: the clickable image board, display clouds, the colour bar.

The RGB image is shown on a *board*: a rectangle on the capture camera's image plane at
depth ``d`` in front of the optical centre, exactly covering the camera's field of view.
Seen from the camera it overlays the scene pixel for pixel; a click ray that hits it maps
back to the pixel ``(u, v)`` by the pinhole model, whatever viewpoint the operator has.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from backend.core.arrays import F32, F64, U8
from backend.core.transforms import invert_T, quat_wxyz_from_matrix, transform_points
from backend.ndt import colormap

# viser draws an image in its local xy plane the OpenCV way (x right, y down, seen looking
# along +z), so the board's axes are the optical camera frame's.
R_CAMERA_BOARD = np.eye(3)


@dataclass(frozen=True)
class ImageBoard:
    """Placement of the RGB image on the camera's image plane.

    Attributes:
        T_base_board: (4, 4) pose of the board centre (viser image frame) in the base frame.
        width_m: Board width [m].
        height_m: Board height [m].
        depth_m: Distance of the board plane from the optical centre [m].
        K: (3, 3) camera matrix [px].
        T_base_camera: (4, 4) camera pose.
        size: Image ``(width, height)`` [px].
    """

    T_base_board: F64
    width_m: float
    height_m: float
    depth_m: float
    K: F64
    T_base_camera: F64
    size: tuple[int, int]

    @property
    def wxyz(self) -> F64:
        return quat_wxyz_from_matrix(self.T_base_board[:3, :3])

    @property
    def position(self) -> F64:
        return np.asarray(self.T_base_board[:3, 3], dtype=np.float64)


def image_board(
    K: ArrayLike, T_base_camera: ArrayLike, width: int, height: int, *, depth_m: float = 0.25
) -> ImageBoard:
    """The board of a ``width`` × ``height`` image at ``depth_m`` in front of the camera.

    The image's outer pixel edges (-0.5 and W-0.5) land on the board's edges, so pixel
    centres map to their true rays.
    """
    Km = np.asarray(K, dtype=np.float64)
    T = np.asarray(T_base_camera, dtype=np.float64)
    fx, fy, cx, cy = Km[0, 0], Km[1, 1], Km[0, 2], Km[1, 2]
    x0, x1 = (-0.5 - cx) / fx * depth_m, (width - 0.5 - cx) / fx * depth_m
    y0, y1 = (-0.5 - cy) / fy * depth_m, (height - 0.5 - cy) / fy * depth_m
    T_camera_board = np.eye(4)
    T_camera_board[:3, :3] = R_CAMERA_BOARD
    T_camera_board[:3, 3] = [0.5 * (x0 + x1), 0.5 * (y0 + y1), depth_m]
    return ImageBoard(
        T_base_board=T @ T_camera_board,
        width_m=float(x1 - x0),
        height_m=float(y1 - y0),
        depth_m=float(depth_m),
        K=Km,
        T_base_camera=T,
        size=(int(width), int(height)),
    )


def ray_to_pixel(board: ImageBoard, origin: ArrayLike, direction: ArrayLike) -> F64 | None:
    """Pixel ``(u, v)`` where a ray (base frame) crosses the board; None if it misses.

    Args:
        board: The board.
        origin: (3,) ray origin in the base frame [m].
        direction: (3,) ray direction in the base frame (any length).
    """
    T_camera_base = invert_T(board.T_base_camera)
    o = transform_points(T_camera_base, np.asarray(origin, dtype=np.float64)[None])[0]
    d = T_camera_base[:3, :3] @ np.asarray(direction, dtype=np.float64)
    if abs(d[2]) < 1e-12:
        return None
    s = (board.depth_m - o[2]) / d[2]
    if s <= 0:
        return None
    p = o + s * d
    u = board.K[0, 0] * p[0] / p[2] + board.K[0, 1] * p[1] / p[2] + board.K[0, 2]
    v = board.K[1, 1] * p[1] / p[2] + board.K[1, 2]
    w, h = board.size
    if not (-0.5 <= u <= w - 0.5 and -0.5 <= v <= h - 0.5):
        return None
    return np.array([u, v])


def pixels_to_board_points(board: ImageBoard, uv: ArrayLike, *, lift_m: float = 1e-3) -> F64:
    """Base-frame points (N, 3) of pixels ``uv`` (N, 2) on the board, ``lift_m`` toward the camera."""
    a = np.atleast_2d(np.asarray(uv, dtype=np.float64))
    Ki = np.linalg.inv(board.K)
    rays = np.concatenate([a, np.ones((len(a), 1))], axis=1) @ Ki.T
    p_camera = rays * (board.depth_m - lift_m)
    return transform_points(board.T_base_camera, p_camera)


def display_cloud(
    depth_m: ArrayLike,
    rgb: ArrayLike,
    K: ArrayLike,
    T_base_camera: ArrayLike,
    *,
    stride: int = 1,
    min_depth_m: float = 0.3,
) -> tuple[F32, U8]:
    """Back-project a depth image for display: float32 points (N, 3) and colours (N, 3).

    Args:
        depth_m: (H, W) depth along the optical axis [m]; 0 = no data.
        rgb: (H, W, 3) uint8 colours.
        K: (3, 3) camera matrix [px].
        T_base_camera: (4, 4) camera pose in the base frame.
        stride: Keep every ``stride``-th pixel in u and v (1 = the full image).
        min_depth_m: Depths below this are dropped [m].
    """
    from backend.perception import backproject

    Z = np.asarray(depth_m, dtype=np.float64)
    mask = np.zeros(Z.shape, dtype=bool)
    mask[::stride, ::stride] = True
    cloud = backproject(Z, K, T_base_camera, min_depth_m=min_depth_m, mask=mask)
    colours = np.asarray(rgb, dtype=np.uint8)[cloud.pixels[:, 1], cloud.pixels[:, 0]]
    return cloud.points.astype(np.float32), np.ascontiguousarray(colours)


def colorbar_image(width: int = 256, height: int = 24) -> U8:
    """A horizontal colour-bar image (height, width, 3) of the NDT colour map, low on the left.

    The map is :func:`backend.ndt.colormap`, the one the C-scan PNGs and the twin use.
    """
    row = colormap(np.linspace(0.0, 1.0, width), 0.0, 1.0)
    return np.ascontiguousarray(np.broadcast_to(row[None], (height, width, 3)))


def overlay_mask(rgb: ArrayLike, mask: NDArray[np.bool_], colour: tuple[int, int, int]) -> U8:
    """The image with ``mask`` pixels blended 45 % toward ``colour``."""
    img = np.asarray(rgb, dtype=np.float32).copy()
    img[mask] = 0.55 * img[mask] + 0.45 * np.asarray(colour, dtype=np.float32)
    return img.astype(np.uint8)
