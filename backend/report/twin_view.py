"""A still picture of a digital twin for the report: the mesh seen from the robot's side.

The report is a self-contained page (printable, no script), so the twin is drawn here into a
PNG rather than in a 3D viewer: an orthographic view along the mean surface normal, tilted
by ``tilt_deg`` about the view's horizontal axis so that curvature reads, faces filled far to
near (painter's order) in their vertex colours shaded by a head light. Colours are the
twin's own (:func:`backend.reconstruction.twin.colour_twin`: the layer's fixed scale,
un-scanned magenta), so the view agrees with the C-scans and the 3D page.
"""

from __future__ import annotations

import numpy as np
import trimesh

from backend.core.arrays import F64, U8
from backend.reconstruction import Twin

from .errors import ReportError

BACKGROUND_RGB = (255, 255, 255)
SUPERSAMPLE = 3
"""Faces are filled at this many times the image size, then averaged down (anti-aliasing)."""


def _view_rotation(normal: F64, tilt_deg: float) -> F64:
    """Rows: image right, image down, toward the viewer (camera looks along -row 2)."""
    z = normal / np.linalg.norm(normal)
    ref = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    up = ref - z * (ref @ z)
    up /= np.linalg.norm(up)
    right = np.cross(up, z)
    R = np.stack([right, -up, z])
    a = np.radians(tilt_deg)
    tilt = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(a), -np.sin(a)], [0.0, np.sin(a), np.cos(a)]])
    return np.asarray(tilt @ R, dtype=np.float64)


def render_twin(
    twin: Twin,
    *,
    width_px: int = 900,
    height_px: int = 600,
    tilt_deg: float = 25.0,
    margin_px: int = 20,
    eye: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> U8:
    """The twin drawn as an (H, W, 3) RGB image.

    Args:
        twin: A twin (its mesh carries vertex colours).
        width_px: Image width.
        height_px: Image height.
        tilt_deg: View elevation above the mean surface normal [deg].
        margin_px: Blank border around the mesh.
        eye: A point on the side to look from (default the base origin: the robot's side
            of the surface in a scan's base frame or a hull twin's reference frame).

    Raises:
        ReportError: The twin has no faces.
    """
    import cv2  # a core dependency; imported here so the report package imports without it

    mesh: trimesh.Trimesh = twin.mesh
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if len(faces) == 0:
        raise ReportError("the twin has no faces to draw")
    v = np.asarray(mesh.vertices, dtype=np.float64)
    fn = np.asarray(mesh.face_normals, dtype=np.float64)
    area = np.asarray(mesh.area_faces, dtype=np.float64)
    normal = (fn * area[:, None]).sum(axis=0)
    if not np.linalg.norm(normal) > 1e-12:
        normal = np.array([0.0, 0.0, 1.0])
    centre = (v.min(axis=0) + v.max(axis=0)) / 2
    if normal @ (np.asarray(eye, dtype=np.float64) - centre) < 0:
        normal = -normal  # seen from the robot's side
    R = _view_rotation(normal, tilt_deg)
    cam = v @ R.T
    lo, hi = cam[:, :2].min(axis=0), cam[:, :2].max(axis=0)
    span = np.maximum(hi - lo, 1e-9)
    ss = SUPERSAMPLE
    W, H = width_px * ss, height_px * ss
    scale = min((W - 2 * ss * margin_px) / span[0], (H - 2 * ss * margin_px) / span[1])
    offset = np.array([W, H]) / 2 - scale * (lo + hi) / 2
    px = cam[:, :2] * scale + offset
    colours = np.asarray(mesh.visual.vertex_colors, dtype=np.float64)[:, :3]  # type: ignore[union-attr]
    face_rgb = colours[faces].mean(axis=1)
    # head light: |cos| between each face normal and the view direction
    shade = 0.45 + 0.55 * np.abs(fn @ R[2])
    face_rgb = np.clip(face_rgb * shade[:, None], 0, 255)
    order = np.argsort(cam[faces, 2].mean(axis=1))  # far (small z) first
    img = np.full((H, W, 3), BACKGROUND_RGB, dtype=np.uint8)
    tri = np.round(px[faces] * 16).astype(np.int32)  # 4 fractional bits
    for f in order:
        c = face_rgb[f]
        # no anti-aliasing per face (it leaves seams between faces): the supersampled
        # image is averaged down instead
        cv2.fillConvexPoly(img, tri[f], (float(c[0]), float(c[1]), float(c[2])), cv2.LINE_8, 4)
    img = np.asarray(cv2.resize(img, (width_px, height_px), interpolation=cv2.INTER_AREA), np.uint8)
    bar = round(0.1 * scale / ss)  # 100 mm scale bar
    if 0 < bar < width_px - 2 * margin_px:
        y = height_px - margin_px // 2 - 4
        cv2.line(img, (margin_px, y), (margin_px + bar, y), (0, 0, 0), 2)
        cv2.putText(
            img,
            "100 mm",
            (margin_px + bar + 6, y + 4),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.45,
            (0, 0, 0),
            1,
            cv2.LINE_AA,
        )
    return img


def png_bytes(rgb: U8) -> bytes:
    """PNG encoding of an RGB (or RGBA) image."""
    import cv2

    a = np.asarray(rgb)
    bgr = cv2.cvtColor(a, cv2.COLOR_RGBA2BGRA if a.shape[2] == 4 else cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".png", bgr)
    if not ok:
        raise ReportError("could not encode the image as PNG")
    return bytes(buf.tobytes())
