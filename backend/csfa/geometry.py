"""Surface geometry of the CSFA (thesis ch. 3.3): the three-laser normal (Eq. 3.2), the
voxel width (Eq. 3.11b), the hashed voxel set, the Gram–Schmidt tangent frame and a local
quadric fit of laser hits.

All positions are base-frame metres; normals are outward unit vectors (away from the part).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from backend.core.arrays import F64

from .errors import CsfaInputError


def normal_from_three(points: ArrayLike, tool_z: ArrayLike) -> F64:
    """Eq. 3.2: ``n_S = −sign(n_F · v1×v2) · v1×v2 / |v1×v2|``.

    Args:
        points: Three surface points (3, 3) [m], any frame.
        tool_z: The tool axis ``n_F`` (3,) in the same frame (pointing into the part).

    Returns:
        The outward unit normal (3,) (opposite to the tool axis).
    """
    q = np.asarray(points, dtype=np.float64)
    c = np.cross(q[1] - q[0], q[2] - q[0])
    norm = float(np.linalg.norm(c))
    if norm < 1e-12:
        raise CsfaInputError("the three laser points are collinear: no normal")
    s = 1.0 if float(np.dot(np.asarray(tool_z, dtype=np.float64), c)) >= 0 else -1.0
    return np.asarray(-s * c / norm, dtype=np.float64)


def voxel_width(step_m: float, kappa_max: float) -> float:
    """Eq. 3.11b: the widest voxel ``w = λ·√(1 − (κ_max λ/2)²)/√3`` for which a step of
    arc length λ always lands in a new voxel.

    Args:
        step_m: The step λ [m] (the spacing).
        kappa_max: Largest expected curvature κ_max [1/m], ≥ 0.

    Raises:
        CsfaInputError: If λ ≤ 0, κ_max < 0 or κ_max·λ ≥ 2 (the step outruns the curvature).
    """
    if step_m <= 0:
        raise CsfaInputError(f"spacing must be > 0 m, got {step_m}", field="spacing")
    if kappa_max < 0 or kappa_max * step_m >= 2.0:
        raise CsfaInputError(
            f"kappa_max must be in [0, 2/spacing) = [0, {2 / step_m:.3g}) 1/m, got {kappa_max}",
            field="kappa_max",
        )
    return step_m * math.sqrt(1.0 - (kappa_max * step_m / 2.0) ** 2) / math.sqrt(3.0)


class VoxelSet:
    """The visited structure: a hashed set of integer voxel keys ``⌊p / w⌋``.

    Args:
        width_m: Voxel width w [m].
    """

    def __init__(self, width_m: float) -> None:
        if width_m <= 0:
            raise CsfaInputError(f"voxel width must be > 0 m, got {width_m}", field="voxel")
        self.width_m = float(width_m)
        self._keys: set[tuple[int, int, int]] = set()

    def key(self, p: ArrayLike) -> tuple[int, int, int]:
        """Integer voxel key of a point (3,) [m]."""
        k = np.floor(np.asarray(p, dtype=np.float64) / self.width_m).astype(np.int64)
        return int(k[0]), int(k[1]), int(k[2])

    def add(self, p: ArrayLike) -> None:
        """Mark the voxel of ``p`` (3,) visited."""
        self._keys.add(self.key(p))

    def __contains__(self, p: object) -> bool:
        return self.key(np.asarray(p, dtype=np.float64)) in self._keys

    def __len__(self) -> int:
        return len(self._keys)


def tangent_frame(normal: ArrayLike, reference: ArrayLike) -> tuple[F64, F64]:
    """Gram–Schmidt the reference direction against the normal: ``(u, v)`` with
    ``u ∥ ref − (ref·n) n`` and ``v = n × u`` (right-handed ``u, v, n``).

    Where the reference is within 1e-6 of the normal, the base x or y axis stands in.
    """
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    for ref in (np.asarray(reference, dtype=np.float64), np.eye(3)[0], np.eye(3)[1]):
        u = ref - float(ref @ n) * n
        norm = float(np.linalg.norm(u))
        if norm > 1e-6:
            u = u / norm
            return u, np.cross(n, u)
    raise CsfaInputError("no tangent direction: normal is degenerate")  # pragma: no cover


class LocalFit(NamedTuple):
    """A local quadric ``h = a + b x + c y + ½(d x² + 2 e x y + f y²)`` along a normal.

    Attributes:
        p: Surface point (3,) on the fitted quadric at the fit's origin axis [m].
        n: Outward unit normal (3,) there.
        shape: Shape operator (2, 2) in the frame's (u, v) axes [1/m]; positive convex.
        u: First tangent axis (3,) of the frame.
        v: Second tangent axis (3,).
        n_hits: Laser hits used.
    """

    p: F64
    n: F64
    shape: F64
    u: F64
    v: F64
    n_hits: int


def fit_local(
    hits: ArrayLike,
    origin: ArrayLike,
    normal: ArrayLike,
    *,
    radius_m: float,
    reference: ArrayLike = (1.0, 0.0, 0.0),
    ridge: float = 1e-6,
) -> LocalFit:
    """Fit the surface near ``origin`` to laser hits: a weighted quadric in the frame
    ``(u, v, normal)`` (a plane when fewer than six hits are near).

    The three beams of one reading sit at the tool's laser radius, so their plane misses the
    surface under the tool by its mean curvature times r²/2 (1.3 mm on the aerofoil's crest)
    and tilts with the curvature's anisotropy; the quadric over the hits of neighbouring
    readings removes both to second order.

    Args:
        hits: Laser hits (M, 3) on the surface [m].
        origin: Point (3,) whose surface foot along ``normal`` is wanted [m].
        normal: Approximate outward normal (3,).
        radius_m: Hits farther than this from the origin's normal line are ignored [m].
        reference: Gram–Schmidt reference of the tangent axes.
        ridge: Tikhonov weight on the curvature terms (keeps a thin set of hits planar).
    """
    H = np.asarray(hits, dtype=np.float64).reshape(-1, 3)
    o = np.asarray(origin, dtype=np.float64)
    n0 = np.asarray(normal, dtype=np.float64)
    n0 = n0 / np.linalg.norm(n0)
    u, v = tangent_frame(n0, reference)
    d = H - o
    x, y, h = d @ u, d @ v, d @ n0
    r2 = x * x + y * y
    sel = r2 <= radius_m**2
    x, y, h = x[sel], y[sel], h[sel]
    m = int(sel.sum())
    if m < 3:
        raise CsfaInputError(f"surface fit needs >= 3 laser hits near the point, got {m}")
    w = np.sqrt(np.exp(-(x * x + y * y) / (0.5 * radius_m) ** 2))
    if m >= 6:
        A = np.stack([np.ones(m), x, y, 0.5 * x * x, x * y, 0.5 * y * y], axis=1)
    else:
        A = np.stack([np.ones(m), x, y], axis=1)
    Aw, hw = A * w[:, None], h * w
    k = A.shape[1]
    reg = np.zeros(k)
    reg[3:] = ridge * float(np.sum(w * w)) * radius_m**4
    coef = np.linalg.solve(Aw.T @ Aw + np.diag(reg), Aw.T @ hw)
    a, b, c = coef[:3]
    # h grows outward: convex means the surface falls away, h'' < 0 → shape operator −H
    shape = -np.array([[coef[3], coef[4]], [coef[4], coef[5]]]) if k == 6 else np.zeros((2, 2))
    nn = n0 - b * u - c * v
    nn = nn / np.linalg.norm(nn)
    u2, v2 = tangent_frame(nn, u)  # the tangent axes of the fitted normal
    return LocalFit(o + a * n0, nn, shape, u2, v2, m)


def predict_neighbour(fit: LocalFit, direction: ArrayLike, step_m: float) -> tuple[F64, F64]:
    """Point and normal a step λ along a tangent direction on the fitted quadric.

    Args:
        fit: The local fit at the current point (``fit.p`` is its origin on the surface).
        direction: Unit tangent (3,) of the step.
        step_m: λ [m].

    Returns:
        Predicted point (3,) and outward normal (3,).
    """
    t = np.asarray(direction, dtype=np.float64)
    du = np.array([float(t @ fit.u), float(t @ fit.v)])
    du = du / max(float(np.linalg.norm(du)), 1e-12) * step_m
    S = fit.shape
    # second order: the surface falls by ½ δᵀSδ along n, the normal turns by Sδ
    drop = 0.5 * float(du @ S @ du)
    g = S @ du
    p = fit.p + du[0] * fit.u + du[1] * fit.v - drop * fit.n
    n = fit.n + g[0] * fit.u + g[1] * fit.v
    return p, n / np.linalg.norm(n)
