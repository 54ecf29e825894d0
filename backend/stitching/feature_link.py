"""The rigid link between two RGB-D captures of one code, from matched pixels (SPEC §5.10).

Thesis ch. 5.3: mask each image around the code's polygon, match SIFT features (Lowe's
ratio test), fit a homography b → a by RANSAC (the code is planar, so one homography maps
its pixels), score it by the SSIM between image a and image b warped into a (Fig. 5.5,
the thesis saw ≥ 0.97), keep the matches within 0.8 px of it, lift both ends to 3D with
the depth, and solve the rigid transform by weighted least squares. The D415's error grows
linearly with range (Eq. 5.2), so the residual of a pair has variance ∝ |P_a|² + |P_b|²
and the MLE (Eq. 5.7) weights each pair by 1 / (|P_a|² + |P_b|²): a weighted Kabsch fit.

Without corners the masks are the whole images: the thesis's whole-image feature
registration baseline (Fig. 5.8), whose homography also has to explain the background.

Frames: ``T_a_b`` maps points of camera b's optical frame into camera a's
(``p_a = T_a_b @ p_b``); pixels are OpenCV's (the centre of pixel (0, 0) is (0, 0)).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from backend.core.arrays import F64, U8, Bool
from backend.core.errors import InvalidInputError

from .errors import StitchingError

RATIO = 0.75
"""Lowe's ratio: a match is kept when its distance is below this fraction of the second best."""
RANSAC_PX = 1.0
"""Reprojection threshold [px] of the homography's RANSAC."""
MASK_MARGIN = 0.15
"""Margin of the code's mask, as a fraction of its mean side on each side (about the
four-module quiet zone of a 21–33 module code, whose outer edge has features too)."""
ROBUST_K = 3.0
"""A pair is an outlier of the 3D fit when its normalised residual exceeds the median by
this many robust (MAD) scales."""
ROBUST_FLOOR_M = 1e-6
"""Residual [m] never treated as an outlier (exact data has a MAD of zero)."""


class FeatureLinkError(StitchingError, InvalidInputError):
    """Two captures cannot be linked by their features (too few matches, no homography)."""


@dataclass(frozen=True)
class FeatureLink:
    """The rigid link between two captures and how well it is supported.

    Attributes:
        T_a_b: (4, 4) pose of camera b in camera a's optical frame (p_a = T_a_b @ p_b).
        ssim: SSIM of the homography: image a against image b warped into a, over a's
            mask where the warp has data (1 is a perfect match).
        n_matches: Matches that passed the ratio test.
        n_inliers: Matches within ``inlier_px`` of the homography with depth at both
            ends, after the robust refit of the 3D transform.
        rms_m: RMS 3D residual |P_a − T_a_b P_b| over the inliers [m].
        H_a_b: (3, 3) homography, pixels of b → pixels of a.
    """

    T_a_b: F64
    ssim: float
    n_matches: int
    n_inliers: int
    rms_m: float
    H_a_b: F64


def weighted_rigid_fit(P_a: F64, P_b: F64, w: F64 | None = None) -> F64:
    """The rigid transform minimising Σ w_i |P_a,i − (R P_b,i + t)|² (weighted Kabsch).

    Args:
        P_a: (N, 3) points in frame a [m].
        P_b: (N, 3) the same points in frame b [m], N ≥ 3 and not all on one line.
        w: (N,) non-negative weights; None: all equal.

    Returns:
        (4, 4) T with P_a ≈ T @ P_b (a proper rotation, det R = +1).

    Raises:
        FeatureLinkError: Mismatched shapes, fewer than 3 points, bad weights, or points
            that do not fix a rotation (collinear).
    """
    a = np.asarray(P_a, dtype=np.float64)
    b = np.asarray(P_b, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3 or a.shape != b.shape:
        raise FeatureLinkError(
            f"P_a and P_b must both be (N, 3), got {a.shape} and {b.shape}", field="P_a"
        )
    if len(a) < 3:
        raise FeatureLinkError(f"a rigid fit needs at least 3 point pairs, got {len(a)}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise FeatureLinkError("P_a and P_b must be finite")
    wt = np.ones(len(a)) if w is None else np.asarray(w, dtype=np.float64)
    if wt.shape != (len(a),) or not np.all(np.isfinite(wt)) or np.any(wt < 0) or wt.sum() <= 0:
        raise FeatureLinkError(
            f"weights must be (N,) = ({len(a)},), finite, >= 0 and not all zero", field="w"
        )
    wn = wt / wt.sum()
    ca, cb = wn @ a, wn @ b
    C = ((b - cb) * wn[:, None]).T @ (a - ca)  # Σ w (P_b − c_b)(P_a − c_a)ᵀ
    U, s, Vt = np.linalg.svd(C)
    if s[1] <= 1e-12 * max(s[0], 1e-300):
        raise FeatureLinkError("the points are collinear (or coincide): no unique rotation")
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1.0, 1.0, d if d != 0 else 1.0]) @ U.T
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = ca - R @ cb
    return T


def _grey(rgb: NDArray[Any], name: str) -> U8:
    import cv2

    img = np.asarray(rgb)
    if img.dtype != np.uint8 or not (img.ndim == 2 or (img.ndim == 3 and img.shape[2] == 3)):
        raise FeatureLinkError(
            f"{name} must be an (H, W, 3) RGB or (H, W) grey uint8 image, "
            f"got {img.dtype} {img.shape}",
            field=name,
        )
    if img.ndim == 2:
        return img
    return np.asarray(cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2GRAY), dtype=np.uint8)


def _check_camera(depth_m: NDArray[Any], K: F64, shape: tuple[int, ...], name: str) -> F64:
    k = np.asarray(K, dtype=np.float64)
    if k.shape != (3, 3) or not np.all(np.isfinite(k)) or k[0, 0] <= 0 or k[1, 1] <= 0:
        raise FeatureLinkError(
            f"K_{name} must be a finite 3x3 camera matrix with positive focal lengths",
            field=f"K_{name}",
        )
    if np.shape(depth_m) != shape:
        raise FeatureLinkError(
            f"depth_{name} must be (H, W) = {shape} like its image, got {np.shape(depth_m)}",
            field=f"depth_{name}",
        )
    return k


def code_mask(corners_px: F64 | None, shape: tuple[int, int], margin: float = MASK_MARGIN) -> Bool:
    """(H, W) mask of a code's polygon grown by ``margin`` × its mean side; all True if None.

    Args:
        corners_px: (4, 2) corners of the code [px] in order around it, or None.
        shape: (H, W) of the image.
        margin: Growth on each side as a fraction of the mean side.
    """
    import cv2

    if corners_px is None:
        return np.ones(shape, dtype=bool)
    c = np.asarray(corners_px, dtype=np.float64)
    if c.shape != (4, 2) or not np.all(np.isfinite(c)):
        raise FeatureLinkError(
            f"corners must be 4 finite (u, v) [px], got shape {c.shape}", field="corners"
        )
    side = float(np.mean(np.linalg.norm(np.roll(c, -1, axis=0) - c, axis=1)))
    centre = c.mean(axis=0)
    # Grow along the directions from the centre; for a square that moves each side out
    # by about margin × side.
    radial = c - centre
    r = np.linalg.norm(radial, axis=1, keepdims=True)
    grown = c + radial / np.maximum(r, 1e-9) * (margin * side * np.sqrt(2.0))
    mask = np.zeros(shape, dtype=np.uint8)
    cv2.fillConvexPoly(mask, np.round(grown).astype(np.int32), 1)
    out: Bool = mask.astype(bool)
    return out


def ssim_map(x: NDArray[Any], y: NDArray[Any], *, sigma: float = 1.5) -> F64:
    """(H, W) SSIM of two grey images (Wang et al. 2004, Gaussian window σ = 1.5 px, 8-bit)."""
    import cv2

    a, b = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    C1, C2 = (0.01 * 255) ** 2, (0.03 * 255) ** 2

    def blur(z: F64) -> F64:
        out = cv2.GaussianBlur(z, (11, 11), sigma, borderType=cv2.BORDER_REFLECT)
        return np.asarray(out, dtype=np.float64)

    mu_a, mu_b = blur(a), blur(b)
    var_a = blur(a * a) - mu_a**2
    var_b = blur(b * b) - mu_b**2
    cov = blur(a * b) - mu_a * mu_b
    num = (2 * mu_a * mu_b + C1) * (2 * cov + C2)
    den = (mu_a**2 + mu_b**2 + C1) * (var_a + var_b + C2)
    out: F64 = num / den
    return out


def _homography_ssim(grey_a: U8, grey_b: U8, H: F64, mask_a: Bool) -> float:
    import cv2

    h, w = grey_a.shape
    warped = cv2.warpPerspective(grey_b, H, (w, h), flags=cv2.INTER_LINEAR)
    cover = cv2.warpPerspective(np.ones_like(grey_b), H, (w, h), flags=cv2.INTER_NEAREST)
    # Leave out a window's width at the warp's edge, where SSIM would see its black border.
    seen = np.asarray(cv2.erode(cover, np.ones((11, 11), np.uint8)), dtype=bool)
    region = mask_a & seen
    if not region.any():
        raise FeatureLinkError("the homography maps image b outside a's mask: no overlap")
    return float(ssim_map(grey_a, warped)[region].mean())


def _lift(uv: F64, depth_m: F64, K: F64) -> tuple[F64, Bool]:
    """(N, 3) camera points [m] of pixels (N, 2) by bilinear depth; (N,) where all 4 had depth."""
    h, w = depth_m.shape
    u0 = np.floor(uv[:, 0]).astype(np.int64)
    v0 = np.floor(uv[:, 1]).astype(np.int64)
    ok = (u0 >= 0) & (v0 >= 0) & (u0 + 1 < w) & (v0 + 1 < h)
    u0c, v0c = np.clip(u0, 0, w - 2), np.clip(v0, 0, h - 2)
    fu, fv = uv[:, 0] - u0c, uv[:, 1] - v0c
    d = np.stack(
        [
            depth_m[v0c, u0c],
            depth_m[v0c, u0c + 1],
            depth_m[v0c + 1, u0c],
            depth_m[v0c + 1, u0c + 1],
        ],
        axis=1,
    )
    # Bilinear only where all four neighbours have depth: a 0 would drag the range down.
    ok &= np.all(np.isfinite(d) & (d > 0), axis=1)
    z = (
        d[:, 0] * (1 - fu) * (1 - fv)
        + d[:, 1] * fu * (1 - fv)
        + d[:, 2] * (1 - fu) * fv
        + d[:, 3] * fu * fv
    )
    rays = np.column_stack([uv, np.ones(len(uv))]) @ np.linalg.inv(K).T
    return rays * np.where(ok, z, 0.0)[:, None], ok


def _robust_fit(P_a: F64, P_b: F64) -> tuple[F64, Bool]:
    """MLE fit (Eq. 5.7), then refits without pairs whose normalised residual is an outlier."""
    w = 1.0 / (np.sum(P_a**2, axis=1) + np.sum(P_b**2, axis=1))
    keep = np.ones(len(P_a), dtype=bool)
    T = weighted_rigid_fit(P_a, P_b, w)
    for _ in range(5):
        r = np.linalg.norm(P_a - (P_b @ T[:3, :3].T + T[:3, 3]), axis=1)
        rn = r * np.sqrt(w)  # residual in units of its own expected spread
        med = float(np.median(rn[keep]))
        scale = 1.4826 * float(np.median(np.abs(rn[keep] - med)))
        new = (rn <= med + ROBUST_K * scale) | (r <= ROBUST_FLOOR_M)
        if new.sum() < 3 or np.array_equal(new, keep):
            break
        keep = new
        T = weighted_rigid_fit(P_a[keep], P_b[keep], w[keep])
    return T, keep


def link_by_features(
    rgb_a: NDArray[Any],
    depth_a: NDArray[Any],
    K_a: F64,
    rgb_b: NDArray[Any],
    depth_b: NDArray[Any],
    K_b: F64,
    *,
    corners_a: F64 | None = None,
    corners_b: F64 | None = None,
    inlier_px: float = 0.8,
    min_inliers: int = 12,
) -> FeatureLink:
    """The pose of camera b in camera a from two RGB-D captures of one code (thesis ch. 5.3).

    Args:
        rgb_a: (H, W, 3) RGB (or (H, W) grey) uint8 image of capture a.
        depth_a: (H, W) depth along a's optical axis [m], aligned with ``rgb_a``; 0 or NaN:
            no data.
        K_a: (3, 3) camera matrix of a [px].
        rgb_b: Image of capture b, as ``rgb_a`` (its size may differ).
        depth_b: Depth of b [m], as ``depth_a``.
        K_b: (3, 3) camera matrix of b [px].
        corners_a: (4, 2) corners of the code in a [px], in order around it; None: the
            whole image (the whole-image baseline, Fig. 5.8).
        corners_b: The same code's corners in b [px]; None: the whole image.
        inlier_px: A match is kept when the homography puts b's end within this distance
            [px] of a's end.
        min_inliers: Pairs the 3D fit must keep.

    Returns:
        The link, with the homography, its SSIM and the fit's support.

    Raises:
        FeatureLinkError: Malformed input, too few matches for a homography, no
            homography, or fewer than ``min_inliers`` pairs with depth.
    """
    import cv2

    grey_a, grey_b = _grey(rgb_a, "rgb_a"), _grey(rgb_b, "rgb_b")
    ka = _check_camera(depth_a, K_a, grey_a.shape, "a")
    kb = _check_camera(depth_b, K_b, grey_b.shape, "b")
    if not (np.isfinite(inlier_px) and inlier_px > 0):
        raise FeatureLinkError(f"inlier_px must be > 0 px, got {inlier_px}", field="inlier_px")
    if min_inliers < 3:
        raise FeatureLinkError(f"min_inliers must be >= 3, got {min_inliers}", field="min_inliers")
    mask_a = code_mask(corners_a, grey_a.shape)
    mask_b = code_mask(corners_b, grey_b.shape)

    sift = cv2.SIFT.create()
    kp_a, des_a = sift.detectAndCompute(grey_a, mask_a.astype(np.uint8))
    kp_b, des_b = sift.detectAndCompute(grey_b, mask_b.astype(np.uint8))
    good: list[tuple[int, int]] = []
    if des_a is not None and des_b is not None and len(kp_a) >= 2 and len(kp_b) >= 2:
        knn = cv2.BFMatcher(cv2.NORM_L2).knnMatch(des_b, des_a, k=2)
        good = [
            (p[0].queryIdx, p[0].trainIdx)
            for p in knn
            if len(p) == 2 and p[0].distance < RATIO * p[1].distance
        ]
    if len(good) < 4:
        raise FeatureLinkError(
            f"only {len(good)} SIFT matches passed the ratio test ({len(kp_a)} and "
            f"{len(kp_b)} keypoints in the masks); a homography needs at least 4: is the "
            "same textured code in both images?"
        )
    uv_b = np.array([kp_b[i].pt for i, _ in good], dtype=np.float64)
    uv_a = np.array([kp_a[j].pt for _, j in good], dtype=np.float64)
    found, _ = cv2.findHomography(uv_b, uv_a, cv2.USAC_MAGSAC, RANSAC_PX, maxIters=5000)
    H = np.full((3, 3), np.nan) if found is None else np.asarray(found, dtype=np.float64)
    if not np.all(np.isfinite(H)) or abs(np.linalg.det(H)) < 1e-12:
        raise FeatureLinkError(
            f"no homography fits the {len(good)} matches (RANSAC at {RANSAC_PX} px)"
        )
    proj = np.column_stack([uv_b, np.ones(len(uv_b))]) @ H.T
    with np.errstate(divide="ignore", invalid="ignore"):
        err = np.linalg.norm(proj[:, :2] / proj[:, 2:3] - uv_a, axis=1)
    near = np.isfinite(err) & (err <= inlier_px)
    P_a, ok_a = _lift(uv_a[near], np.asarray(depth_a, dtype=np.float64), ka)
    P_b, ok_b = _lift(uv_b[near], np.asarray(depth_b, dtype=np.float64), kb)
    ok = ok_a & ok_b
    if ok.sum() < min_inliers:
        raise FeatureLinkError(
            f"only {int(ok.sum())} of {len(good)} matches lie within {inlier_px} px of the "
            f"homography with depth at both ends ({int(near.sum())} without the depth "
            f"check); min_inliers = {min_inliers} are needed"
        )
    T, keep = _robust_fit(P_a[ok], P_b[ok])
    if keep.sum() < min_inliers:
        raise FeatureLinkError(
            f"only {int(keep.sum())} pairs survive the robust 3D fit; "
            f"min_inliers = {min_inliers} are needed"
        )
    res = P_a[ok][keep] - (P_b[ok][keep] @ T[:3, :3].T + T[:3, 3])
    return FeatureLink(
        T_a_b=T,
        ssim=_homography_ssim(grey_a, grey_b, H, mask_a),
        n_matches=len(good),
        n_inliers=int(keep.sum()),
        rms_m=float(np.sqrt(np.mean(np.sum(res**2, axis=1)))),
        H_a_b=H,
    )
