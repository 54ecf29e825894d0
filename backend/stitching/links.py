"""Links between stations: where two stations saw the same code (SPEC §5.10, thesis ch. 5.3).

A *sighting* is one code in one capture: its payload, its corners and, for the pose
methods, its pose in the camera frame. Per code and station the best sighting (the
code nearest and most face-on, see :func:`_score`) stands for the station. For every
code seen from two stations a and b, the link ``T_a_b`` is base b's pose in base a's
frame (``p_a = T_a_b @ p_b``):

- ``plane`` / ``pnp``: ``T_a_b = (T_a_cam · T_cam_marker)_a · inv((T_b_cam · T_cam_marker)_b)``
  from :func:`backend.stitching.pose_plane` or :func:`backend.stitching.pose_pnp`;
- ``thesis``: the camera-to-camera transform of the masked-SIFT homography lifted with
  depth (:func:`backend.stitching.link_by_features`), ``T_a_b = T_a_cam_a · T_cam_a_cam_b ·
  inv(T_b_cam_b)`` (Eq. 5.8b with ``R · T = T_base_camera``).

Each link carries the method's expected error at its range (:data:`LINK_SIGMA`), the
weights of the frame graph (:mod:`backend.stitching.pose_graph`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from itertools import combinations
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from backend.core.arrays import F64
from backend.core.transforms import invert_T

from .errors import MarkerPoseError, StitchingError
from .marker_pose import MarkerPose, pose_plane, pose_pnp

Method = Literal["thesis", "pnp", "plane"]
METHODS: tuple[Method, ...] = ("thesis", "pnp", "plane")
BEST: Method = "plane"
"""The method ``best`` stands for."""
LINK_SIGMA: dict[Method, tuple[float, float]] = {
    "plane": (0.0007, 0.0012),
    "pnp": (0.003, 0.008),
    "thesis": (0.0025, 0.005),
}
"""Expected error of one link at 0.5 m per method: (position at the code [m], rotation [rad]).

At range r the position error grows as (r / 0.5 m)² and the rotation error as r / 0.5 m
(depth noise grows with r², a code's image shrinks with r). The plane figures are set near
what its links show with exact calibration (0.3–1.6 mrad in one ``bench/hull`` trial); the
hand-eye calibration's share is added per link (:func:`link_sigma`). ``pnp`` and ``thesis``
are the thesis's figures (ch. 5.3).
"""


@dataclass(frozen=True)
class StationCapture:
    """One capture as the stitcher sees it: nominal calibration only, no ground truth.

    Attributes:
        name: Where it came from (a folder, a capture id) for messages.
        station: Station name; captures of one station share its base frame.
        rgb: (H, W, 3) uint8 colour image.
        depth_m: (H, W) float32 depth aligned with the colour image [m], 0 = none.
        K: (3, 3) camera matrix [px].
        T_base_camera: (4, 4) nominal camera pose in the station's base frame.
    """

    name: str
    station: str
    rgb: NDArray[np.uint8]
    depth_m: NDArray[np.float32]
    K: F64
    T_base_camera: F64


@dataclass(frozen=True)
class Sighting:
    """One code in one capture.

    Attributes:
        capture: Index into the stitcher's captures.
        payload: The code's text.
        corners_px: (4, 2) fitted corners [px].
        pose: The code's pose in the camera frame (None where the estimator failed).
        range_m: Distance of the code's centre from the camera [m].
    """

    capture: int
    payload: str
    corners_px: F64
    pose: MarkerPose | None
    range_m: float


@dataclass(frozen=True)
class Link:
    """Base b's pose in base a's frame through one code seen from both.

    Attributes:
        a, b: Station names.
        marker: The code's payload.
        method: How it was estimated.
        T_a_b: (4, 4) ``p_a = T_a_b @ p_b``.
        sigma_t_m: Expected position error [m].
        sigma_r_rad: Expected rotation error [rad].
        ssim: The homography's SSIM (``thesis`` only, else None).
        range_m: The larger of the two sightings' ranges [m].
        code_b: (3,) the code's centre in base b's frame [m], where the link's errors
            are stated (``sigma_t_m`` is the position error there); None: at b's origin.
    """

    a: str
    b: str
    marker: str
    method: Method
    T_a_b: F64
    sigma_t_m: float
    sigma_r_rad: float
    ssim: float | None
    range_m: float
    code_b: F64 | None = None


def sightings(
    captures: Sequence[StationCapture],
    code_size_m: Callable[[str], float],
    method: Method,
    decoded: Sequence[Sequence[tuple[str, F64]]],
) -> list[Sighting]:
    """Every decoded code of every capture with its pose by ``method``.

    Args:
        captures: The captures.
        code_size_m: Side of a code's module grid [m] by payload.
        method: ``plane`` and ``thesis`` use the depth plane (the thesis method only for the
            range and the choice of sighting), ``pnp`` the corners alone.
        decoded: Per capture, its codes as ``(payload, corners (4, 2))``.
    """
    out = []
    for i, (cap, codes) in enumerate(zip(captures, decoded, strict=True)):
        for payload, corners in codes:
            size = code_size_m(payload)
            pose: MarkerPose | None
            try:
                if method == "pnp":
                    pose = pose_pnp(corners, cap.K, size)
                else:
                    pose = pose_plane(corners, cap.depth_m, cap.K, size)
            except MarkerPoseError:
                pose = None
            rng = float(np.linalg.norm(pose.T_camera_marker[:3, 3])) if pose else float("inf")
            out.append(Sighting(i, payload, np.asarray(corners, dtype=np.float64), pose, rng))
    return out


def _score(s: Sighting) -> float:
    """Lower is better: the code's range, doubled when it is seen at 60° (foreshortening)."""
    if s.pose is None:
        return float("inf")
    z = s.pose.T_camera_marker[:3, 2]
    cos = abs(float(z @ s.pose.T_camera_marker[:3, 3])) / max(s.range_m, 1e-9)
    return s.range_m / max(cos, 0.1)


def best_sightings(
    captures: Sequence[StationCapture], found: Sequence[Sighting]
) -> dict[str, dict[str, Sighting]]:
    """Per payload, per station, the sighting that stands for the station."""
    best: dict[str, dict[str, Sighting]] = {}
    for s in found:
        st = captures[s.capture].station
        cur = best.setdefault(s.payload, {}).get(st)
        if cur is None or _score(s) < _score(cur):
            best[s.payload][st] = s
    return best


HAND_EYE_SIGMA = (0.001, float(np.radians(0.2)))
"""Accuracy of the camera's hand-eye calibration: (position [m], rotation [rad])."""


def link_sigma(
    method: Method, range_m: float, T_cam_a_cam_b: F64 | None = None
) -> tuple[float, float]:
    """Expected (position [m], rotation [rad]) error of a link.

    Args:
        method: How the link was estimated.
        range_m: The farther sighting's range [m].
        T_cam_a_cam_b: The motion between the two shots' cameras (4, 4). A hand-eye error
            E enters the link as ``E · M · inv(E)`` against ``M``: it cancels for two shots
            from the same camera pose and grows with ``2 sin(Δ/2)`` of their relative
            rotation Δ (and with the rotation error times the distance between them).
    """
    st, sr = LINK_SIGMA[method]
    q = max(range_m, 0.2) / 0.5
    st, sr = st * q * q, sr * q
    if T_cam_a_cam_b is not None:
        R = T_cam_a_cam_b[:3, :3]
        chord = 2.0 * np.sin(0.5 * np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))
        he_t, he_r = HAND_EYE_SIGMA
        lever = float(np.linalg.norm(T_cam_a_cam_b[:3, 3]))
        st = float(np.hypot(st, np.hypot(chord * he_t, lever * he_r)))
        sr = float(np.hypot(sr, chord * he_r))
    return st, sr


def _code_in_base(captures: Sequence[StationCapture], s: Sighting) -> F64 | None:
    """The code's pose (4, 4) in its station's base frame (None without a pose)."""
    if s.pose is None:
        return None
    return np.asarray(captures[s.capture].T_base_camera @ s.pose.T_camera_marker)


def _feature_link(
    captures: Sequence[StationCapture], sa: Sighting, sb: Sighting
) -> tuple[F64, float]:
    from .feature_link import link_by_features

    ca, cb = captures[sa.capture], captures[sb.capture]
    fl = link_by_features(
        ca.rgb,
        ca.depth_m,
        ca.K,
        cb.rgb,
        cb.depth_m,
        cb.K,
        corners_a=sa.corners_px,
        corners_b=sb.corners_px,
    )
    return ca.T_base_camera @ fl.T_a_b @ invert_T(cb.T_base_camera), float(fl.ssim)


def station_links(
    captures: Sequence[StationCapture],
    best: dict[str, dict[str, Sighting]],
    method: Method,
) -> tuple[list[Link], list[str]]:
    """A link per code and pair of stations that saw it, and notes on what could not link.

    Returns:
        ``(links, notes)``: the notes name each code whose pose or features failed.
    """
    links, notes = [], []
    for payload in sorted(best):
        by_station = best[payload]
        for a, b in combinations(sorted(by_station), 2):
            sa, sb = by_station[a], by_station[b]
            A, B = _code_in_base(captures, sa), _code_in_base(captures, sb)
            rng = max(sa.range_m, sb.range_m)
            ssim: float | None = None
            T: F64
            if method == "thesis":
                try:
                    T, ssim = _feature_link(captures, sa, sb)
                except StitchingError as exc:
                    notes.append(f"code {payload!r}, stations {a} and {b}: {exc}")
                    continue
            elif A is not None and B is not None:
                T = A @ invert_T(B)
            else:
                notes.append(
                    f"code {payload!r}, stations {a} and {b}: no pose of the code "
                    "(too little depth on it, or seen edge-on)"
                )
                continue
            M = (
                invert_T(captures[sa.capture].T_base_camera)
                @ T
                @ captures[sb.capture].T_base_camera
            )
            st, sr = link_sigma(method, rng if np.isfinite(rng) else 1.0, M)
            code_b = None if B is None else B[:3, 3].copy()
            links.append(Link(a, b, payload, method, T, st, sr, ssim, rng, code_b))
    return links, notes


__all__ = [
    "BEST",
    "HAND_EYE_SIGMA",
    "LINK_SIGMA",
    "METHODS",
    "Link",
    "Method",
    "Sighting",
    "StationCapture",
    "best_sightings",
    "link_sigma",
    "sightings",
    "station_links",
]
