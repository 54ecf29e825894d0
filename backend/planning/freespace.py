"""What the capture's camera saw: free space in front of the depth image, its shadow behind.

Along each pixel's ray the space in front of the observed depth is free and the space
behind it (inside the part, or hidden by it) is occupied. Pixels without depth (0, or
nearer than the minimum range: glare, grazing angles, a port hole) take the depth of
the nearest valid pixel: the surface is assumed to continue across a dropout at its rim.

Past the image's edge the surface is assumed to continue for ``continuation_m`` along
the plane of the last seen strip or at the border's depth, whichever is nearer to the
camera: inverse depth ``w = 1/D`` is affine in the pixel coordinates on a plane, so the
continuation at Δ pixels past a border pixel b is ``w_b + max(g_b, 0)·Δ`` with ``g_b``
the outward gradient of w between the border strip and the strip ``strip_px`` pixels
inside it (averaged over ``ALONG_PX`` pixels along the edge, so that the camera's
noise, multiplied by the band's length, does not bend it; a line across the edge whose
inverse depth steps by more than ``JUMP_REL`` between neighbours is an occluding edge
and adds no gradient). The border's value is never behind the line's own border strip. A
surface receding past the edge (``g_b < 0``) is continued at the border's depth; one
approaching the camera (the hull's near side) is continued along its plane, which for a
convex or flat surface lies in front of the true one. Beyond the band, and behind the
camera plane, this module says nothing (see :mod:`backend.planning.environment` for
the policy there).

A ball B(x, ρ) is tested in O(1): x in the optical frame, the exact pixel interval of its
tangent cone per image axis plus one pixel, and the smallest depth over that square
footprint (its part inside the image) by four look-ups in a sparse table of 2^k × 2^k
block minima; the ball may reach the shadow iff its farthest depth ``z + ρ`` reaches that
minimum. Its part past the edges is tested against the continuation with 1-D sparse
tables of ``w_b`` and ``max(g_b, 0)`` along each side.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.ndimage import maximum_filter1d, uniform_filter1d

from backend.core.arrays import F32, F64, Bool
from backend.perception import MIN_DEPTH_M, PixelCloud

from .errors import PlanInputError

EDGE_PX = 4
"""Width of the strips whose mean inverse depth sets the continuation [px]."""
ALONG_PX = 31
"""Pixels along the edge averaged into each border pixel's continuation."""
JUMP_REL = 0.05
"""A relative step of inverse depth between neighbouring pixels across the edge strip
above this is an occluding edge, not a slope (a plane at 85° incidence steps ≈ 1 %)."""


def block_minima(D: F32, levels: int) -> F32:
    """(L, H, W) sparse table: level k holds the minimum over [v, v+2^k) × [u, u+2^k).

    Blocks are cut at the image's edge (they hold the minimum of their part inside it).
    """
    H, W = D.shape
    out = np.empty((levels, H, W), dtype=np.float32)
    out[0] = D
    for k in range(1, levels):
        s = 1 << (k - 1)
        a = out[k - 1]
        m = out[k]
        np.copyto(m, a)
        if s < W:
            np.minimum(m[:, : W - s], a[:, s:], out=m[:, : W - s])
        if s < H:
            np.minimum(m[: H - s], m[s:].copy(), out=m[: H - s])
    return out


def _range_max_table(a: F64) -> F64:
    """(L, n) 1-D sparse table of maxima over [i, i+2^k) (cut at the end)."""
    n = a.shape[0]
    levels = max(int(np.ceil(np.log2(max(n, 1)))) + 1, 1)
    out = np.empty((levels, n))
    out[0] = a
    for k in range(1, levels):
        s = 1 << (k - 1)
        out[k] = out[k - 1]
        if s < n:
            np.maximum(out[k, : n - s], out[k - 1, s:], out=out[k, : n - s])
    return out


_LOG2 = np.concatenate([[0], np.floor(np.log2(np.arange(1, 1 << 16))).astype(np.int64)])
"""floor(log2(n)) for n < 2^16 (0 for n = 0)."""


def _range_max(table: F64, lo: NDArray[np.int64], hi: NDArray[np.int64]) -> F64:
    """Maxima (K,) over the inclusive index ranges [lo, hi] (0 ≤ lo ≤ hi < n) of a table."""
    k = _LOG2[np.minimum(hi - lo + 1, table.shape[1])]
    return np.asarray(
        np.maximum(table[k, lo], table[k, np.maximum(hi - np.left_shift(1, k) + 1, lo)])
    )


def _tangent_interval(a: F64, z: F64, rho: F64) -> tuple[F64, F64]:
    """Exact interval (lo, hi) of a/z over the disc of radius ρ about (a, z) (z > ρ) [1]."""
    s = np.sqrt(np.maximum(a * a + z * z - rho * rho, 1e-18))
    lo = (a * s - rho * z) / (z * s + rho * a)
    hi = (a * s + rho * z) / (z * s - rho * a)
    return lo, hi


@dataclass(frozen=True)
class Continuation:
    """The surface assumed past one image side: inverse depth ``w_b + g_b·Δ`` [1/m].

    Attributes:
        w: (L, n) range-max table of the border pixels' inverse depth [1/m].
        g: (L, n) range-max table of their outward gradients, ≥ 0 [1/(m px)].
        band: (L, n) range-max table of the band width past each border pixel [px].
        w_low: (L, n) range-max table of minus the border pixels' inverse depth.
    """

    w: F64
    g: F64
    band: F64
    w_low: F64


@dataclass(frozen=True)
class FreeSpace:
    """Free space and shadow of a depth image, with its continuation past the edges.

    Attributes:
        R_base_camera: (3, 3) camera orientation in the base frame.
        t_base_camera: (3,) optical centre in the base frame [m].
        K: (3, 3) camera matrix [px].
        table: (L, H, W) block minima of the depth image [m] (no-data filled).
        sides: Continuations past the left, right, top and bottom edges.
        continuation_m: Length of the continuation past the edge at the border's depth [m].
        shell_m: Thickness of the continued surface [m]: a ball deeper than this behind
            all of it is not in its shadow (to be there the robot would pass through it).
        global_min_m: Smallest depth of the image and its continuation [m].
        near_m: Balls reaching this close to the camera plane use ``global_min_m`` [m].
    """

    R_base_camera: F64
    t_base_camera: F64
    K: F64
    table: F32
    sides: tuple[Continuation, Continuation, Continuation, Continuation]
    continuation_m: float
    shell_m: float
    global_min_m: float
    near_m: float = 0.02

    @classmethod
    def from_depth(
        cls,
        depth_m: ArrayLike,
        K: ArrayLike,
        T_base_camera: ArrayLike,
        *,
        min_depth_m: float = MIN_DEPTH_M,
        continuation_m: float = 0.3,
        shell_m: float = np.inf,
        strip_px: int = 48,
        levels: int = 10,
    ) -> FreeSpace:
        """Build from a depth image (H, W) [m] (0 = no data), its K and camera pose.

        Args:
            depth_m: Optical-axis depth per pixel [m]; 0 (or below ``min_depth_m``) is
                no data.
            K: (3, 3) camera matrix [px].
            T_base_camera: (4, 4) camera pose in the base frame.
            min_depth_m: Depths below this are no data [m].
            continuation_m: Length of the assumed continuation past each edge [m] (at
                the border pixel's depth D: ``f · continuation_m / D`` pixels).
            strip_px: Width of the strip inside each edge whose gradient is continued [px].
            levels: Block sizes 1 … 2^(levels−1) px; wider footprints use the global
                minimum.
        """
        D = np.asarray(depth_m, dtype=np.float32)
        if D.ndim != 2 or min(D.shape) < 2 * strip_px + 2:
            raise PlanInputError(
                f"the depth image must be (H, W) with both sides > {2 * strip_px + 2} px, "
                f"got shape {D.shape}",
                field="depth",
            )
        valid = np.isfinite(D) & (np.float64(min_depth_m) <= D)
        if not valid.any():
            raise PlanInputError("the depth image has no valid pixel", field="depth")
        if not valid.all():
            D = _fill_nearest(D, valid)
        table = block_minima(D, levels)
        w = 1.0 / D.astype(np.float64)
        sides = []
        k = strip_px
        Kf = np.asarray(K, dtype=np.float64)
        for edge, inner, profile, f in (
            # border strip, inner strip, the lines from the border to the inner strip
            (w[:, :EDGE_PX], w[:, k - EDGE_PX : k + EDGE_PX], w[:, : k + 1], Kf[0, 0]),  # left
            (w[:, -EDGE_PX:], w[:, -k - EDGE_PX : -k + EDGE_PX], w[:, -k - 1 :], Kf[0, 0]),
            (w[:EDGE_PX].T, w[k - EDGE_PX : k + EDGE_PX].T, w[: k + 1].T, Kf[1, 1]),  # top
            (w[-EDGE_PX:].T, w[-k - EDGE_PX : -k + EDGE_PX].T, w[-k - 1 :].T, Kf[1, 1]),
        ):
            # the edge strip's centre is (EDGE_PX − 1)/2 px in, the inner one k − 1/2 px:
            # the gradient between them per line across the edge, 0 on a line whose
            # profile jumps (an occluding edge: the strips see two surfaces, and the
            # step is no slope of the border's surface)
            c_edge = 0.5 * (EDGE_PX - 1)
            e_line = edge.mean(axis=1)
            g_line = (e_line - inner.mean(axis=1)) / (k - 0.5 - c_edge)
            g_line[_jumps(profile)] = 0.0
            # means along the edge: the camera's noise, amplified by the length of the
            # band, would otherwise bend the continuation at random
            e = uniform_filter1d(e_line, ALONG_PX, mode="nearest")
            g = np.maximum(uniform_filter1d(g_line, ALONG_PX, mode="nearest"), 0.0)
            # the border pixel's value extrapolated outward along it, along the edge the
            # largest (nearest) over the averaging window, and never behind the line's
            # own border strip (a step along the edge, a corner)
            wb = np.maximum(maximum_filter1d(e + g * c_edge, ALONG_PX, mode="nearest"), e_line)
            band = f * float(continuation_m) * wb  # f · L / D
            sides.append(
                Continuation(
                    _range_max_table(wb),
                    _range_max_table(g),
                    _range_max_table(band),
                    _range_max_table(-wb),
                )
            )
        w_far = max(float(s.w[-1].max() + s.g[-1].max() * s.band[-1].max()) for s in sides)
        T = np.asarray(T_base_camera, dtype=np.float64)
        return cls(
            R_base_camera=T[:3, :3].copy(),
            t_base_camera=T[:3, 3].copy(),
            K=np.asarray(K, dtype=np.float64),
            table=table,
            sides=(sides[0], sides[1], sides[2], sides[3]),
            continuation_m=float(continuation_m),
            shell_m=float(shell_m),
            global_min_m=float(min(float(D.min()), 1.0 / w_far)),
        )

    @classmethod
    def from_cloud(cls, cloud: PixelCloud, **kwargs: float) -> FreeSpace:
        """Build from a :class:`PixelCloud` (its dropped pixels are no data)."""
        H, W = cloud.shape
        D = np.zeros((H, W), dtype=np.float32)
        D[cloud.pixels[:, 1], cloud.pixels[:, 0]] = cloud.depth
        return cls.from_depth(D, cloud.K, cloud.T_base_camera, **kwargs)  # type: ignore[arg-type]

    @property
    def shape(self) -> tuple[int, int]:
        """Image size ``(H, W)`` [px]."""
        return (int(self.table.shape[1]), int(self.table.shape[2]))

    def to_camera(self, x: ArrayLike) -> F64:
        """Points (K, 3) from the base frame to the optical frame."""
        P = np.asarray(x, dtype=np.float64).reshape(-1, 3)
        R, t = self.R_base_camera, self.t_base_camera
        d0, d1, d2 = P[:, 0] - t[0], P[:, 1] - t[1], P[:, 2] - t[2]
        # (P − t) · R written out: a (K, 3)·(3, 3) BLAS call is slower on a busy machine
        out = np.empty_like(P)
        for j in range(3):
            out[:, j] = d0 * R[0, j] + d1 * R[1, j] + d2 * R[2, j]
        return out

    def footprint(self, p: F64, rho: F64) -> tuple[NDArray[np.int64], ...]:
        """Pixel bounds ``(u0, u1, v0, v1)`` (inclusive, unclamped) of balls (p (K, 3)
        optical frame with z > ρ, radii (K,)): every ray through a ball passes through
        a pixel in that rectangle (one pixel added on each side for rounding)."""
        K = self.K
        z = p[:, 2]
        out = []
        for a, f, c in ((p[:, 0], K[0, 0], K[0, 2]), (p[:, 1], K[1, 1], K[1, 2])):
            lo, hi = _tangent_interval(a, z, rho)
            # far past any image the int conversion stays finite
            out.append(np.floor(np.maximum(f * lo + (c + 0.5), -1e7)).astype(np.int64) - 1)
            out.append(np.floor(np.minimum(f * hi + (c + 0.5), 1e7)).astype(np.int64) + 1)
        return out[0], out[1], out[2], out[3]

    def shadow_hits(self, x: ArrayLike, radius: ArrayLike) -> Bool:
        """(...,) True where the ball (centre x (..., 3) [m] base frame, radius (...,) [m])
        may reach the space behind the observed depth or behind its continuation past
        the edges (conservative: False means certainly in front of both)."""
        image, band = self.shadow_parts(x, radius)
        return np.asarray(image | band)

    def shadow_parts(self, x: ArrayLike, radius: ArrayLike) -> tuple[Bool, Bool]:
        """Like :meth:`shadow_hits`, split: ``(image, band)``, (...,) each: the ball may
        reach the shadow of the image (or, reaching the camera plane, anything), and
        it may reach the shadow of the continuation past the edges."""
        X = np.asarray(x, dtype=np.float64)
        shape = X.shape[:-1]
        rho = np.broadcast_to(np.asarray(radius, dtype=np.float64), shape).reshape(-1)
        p = self.to_camera(X)
        z = p[:, 2]
        image = z + rho >= self.global_min_m  # beyond every depth: decided below
        band = np.zeros_like(image)
        plane = np.nonzero(image & (z - rho <= self.near_m))[0]
        if plane.size:
            # reaching the camera plane: shadow only where the ball meets the view's
            # frustum widened by the continuation's band (no footprint to look at)
            image[plane] = self._meets_frustum(p[plane], rho[plane])
        f = np.nonzero(image & (z - rho > self.near_m))[0]
        if f.size == 0:
            return image.reshape(shape), band.reshape(shape)
        pf, zf, rf = p[f], z[f], rho[f]
        far = zf + rf
        u0, u1, v0, v1 = self.footprint(pf, rf)
        H, W = self.shape
        t = self.table
        L = t.shape[0]
        hit = np.zeros(f.size, dtype=bool)
        # the footprint's part inside the image: its smallest observed depth, from the
        # four 2^k blocks that cover the square of side s ≥ both sides of the footprint
        inside = np.nonzero((u1 >= 0) & (u0 <= W - 1) & (v1 >= 0) & (v0 <= H - 1))[0]
        if inside.size:
            a0, a1, b0 = u0[inside], u1[inside], v0[inside]
            side = np.maximum(a1 - a0, v1[inside] - b0) + 1
            wide = side >= (1 << L)
            k = _LOG2[np.minimum(side, (1 << L) - 1)]  # floor(log2(side))
            blk = np.left_shift(1, k)
            ua = np.minimum(np.maximum(a0, 0), W - 1)
            ub = np.minimum(np.maximum(a0 + side - blk, 0), W - 1)
            va = np.minimum(np.maximum(b0, 0), H - 1) * W + k * (H * W)
            vb = np.minimum(np.maximum(b0 + side - blk, 0), H - 1) * W + k * (H * W)
            flat = t.reshape(-1)
            dmin = np.minimum(
                np.minimum(flat[va + ua], flat[va + ub]), np.minimum(flat[vb + ua], flat[vb + ub])
            )
            hit[inside] = (far[inside] >= dmin) | wide
        # the footprint's part past each edge, within the band: the continuation
        bhit = np.zeros(f.size, dtype=bool)
        inv_far = 1.0 / far
        for s, lo_out, hi_out, lo_along, hi_along, n_along in (
            (0, -u1, -u0, v0, v1, H),  # left: Δ = −u
            (1, u0 - (W - 1), u1 - (W - 1), v0, v1, H),  # right: Δ = u − (W − 1)
            (2, -v1, -v0, u0, u1, W),  # top
            (3, v0 - (H - 1), v1 - (H - 1), u0, u1, W),  # bottom
        ):
            j = np.nonzero(hi_out > 0)[0]
            if j.size == 0:
                continue
            c = self.sides[s]
            a = np.minimum(np.maximum(lo_along[j], 0), n_along - 1)
            bb = np.minimum(np.maximum(hi_along[j], 0), n_along - 1)
            width = _range_max(c.band, a, bb)
            near = lo_out[j] <= width
            j, a, bb, width = j[near], a[near], bb[near], width[near]
            if j.size == 0:
                continue
            delta = np.minimum(hi_out[j], width)
            w = _range_max(c.w, a, bb) + _range_max(c.g, a, bb) * delta
            hit_j = w >= inv_far[j]
            if np.isfinite(self.shell_m):
                # deeper than the shell behind the farthest continuation: not its shadow
                d_far = -1.0 / _range_max(c.w_low, a, bb)
                hit_j &= zf[j] - rf[j] <= d_far + self.shell_m
            bhit[j] |= hit_j
        image[f] = hit
        band[f] = bhit
        return image.reshape(shape), band.reshape(shape)

    def _meets_frustum(self, p: F64, rho: F64) -> Bool:
        """(K,) True where balls (optical frame p (K, 3), radii (K,)) may meet the pyramid
        of the image's rays widened on each side by the continuation's widest band."""
        H, W = self.shape
        K = self.K
        out = np.ones(p.shape[0], dtype=bool)
        for axis, f, c, n, (lo, hi) in (
            (0, K[0, 0], K[0, 2], W, (self.sides[0], self.sides[1])),
            (1, K[1, 1], K[1, 2], H, (self.sides[2], self.sides[3])),
        ):
            for sign, side, edge in ((-1.0, lo, c + 0.5), (1.0, hi, n - 0.5 - c)):
                t = (edge + 1.0 + float(side.band[-1].max())) / f  # tan of the half angle
                if not np.isfinite(t) or t > 1e3:
                    continue
                # signed distance from the centre to the side plane s·a − t·z = 0
                dist = (sign * p[:, axis] - t * p[:, 2]) / np.sqrt(1.0 + t * t)
                out &= dist <= rho
        return out

    def hits(self, x: ArrayLike, radius: ArrayLike) -> Bool:
        """Same as :meth:`shadow_hits`."""
        return self.shadow_hits(x, radius)

    def in_view(self, x: ArrayLike, radius: ArrayLike) -> Bool:
        """(...,) True where every ray through the ball passes through the image (the
        ball lies in the camera's view frustum, farther than ``near_m``)."""
        X = np.asarray(x, dtype=np.float64)
        shape = X.shape[:-1]
        rho = np.broadcast_to(np.asarray(radius, dtype=np.float64), shape).reshape(-1)
        p = self.to_camera(X.reshape(-1, 3))
        out = p[:, 2] - rho > self.near_m
        if out.any():
            i = np.nonzero(out)[0]
            u0, u1, v0, v1 = self.footprint(p[i], rho[i])
            H, W = self.shape
            out[i] = (u0 >= 0) & (u1 <= W - 1) & (v0 >= 0) & (v1 <= H - 1)
        return out.reshape(shape)


def _jumps(profile: F64) -> Bool:
    """(n,) True where a line (a row of ``profile`` (n, m), inverse depths across the
    edge) steps by more than ``JUMP_REL`` of its inverse depth between neighbours."""
    step = np.abs(np.diff(profile, axis=1)) / np.minimum(profile[:, 1:], profile[:, :-1])
    return np.asarray(step.max(axis=1) > JUMP_REL)


def _fill_nearest(D: F32, valid: Bool) -> F32:
    """No-data pixels take the depth of the nearest valid pixel."""
    import cv2

    # distanceTransformWithLabels labels each pixel with its nearest zero pixel
    _, labels = cv2.distanceTransformWithLabels(
        (~valid).astype(np.uint8), cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL
    )
    vv, uu = np.nonzero(valid)
    lut = np.empty(labels.max() + 1, dtype=np.float32)
    lut[labels[vv, uu]] = D[vv, uu]
    return np.asarray(lut[labels], dtype=np.float32)
