"""The closed-form solve of UR inverse kinematics on a block of poses.

Owns :func:`_solve_block` and its numeric helpers (see :mod:`backend.robot.ik` for the
method and the branch order): blocks of m poses are solved by numpy expressions on
(2[, 2[, 2]], m) arrays that stay in cache, with 16 arctangents and 4 arccosines per pose
(the sign structure of the branches gives the rest) and no sin/cos. Lengths are [m],
angles [rad].
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from backend.core.arrays import F64

from .description import RobotDescription
from .wraps import _wrap_inplace, wrap_to_pi

# Rounding slack for "just reachable" poses; the FK error it allows is < 1e-10 m.
_REACH_SLACK = 1e-10
# Below this |sin θ5| the wrist is exactly singular and θ6 is chosen for the elbow.
_WRIST_EXACT = 1e-12
# θ6 = atan2(-zy, zx) carries a rounding error ~ε/|sin θ5| that moves the wrist-1 centre by
# d5 times that; the elbow's reach test allows for it (capped: FK error < 1e-9 m).
_EPS = float(np.finfo(np.float64).eps)
_ELBOW_SLACK_MAX = 2e-9
# Below this many values per array the per-call overhead of numpy dominates.
_SMALL_BLOCK = 256


class _Params(NamedTuple):
    """The DH lengths [m] IK needs, as floats."""

    d1: float
    d4: float
    d5: float
    d6: float
    a2: float
    a3: float
    narrow: bool
    """Some joint range is narrower than (-π, π]: branches are checked against it."""


@functools.lru_cache(maxsize=16)
def _params(robot: RobotDescription) -> _Params:
    """The floats IK needs from a (frozen, identity-hashed) description, computed once."""
    d, a = robot.d, robot.a
    return _Params(
        d1=float(d[0]),
        d4=float(d[3]),
        d5=float(d[4]),
        d6=float(d[5]),
        a2=float(a[1]),
        a3=float(a[2]),
        narrow=bool(np.any(robot.q_min > -np.pi) or np.any(robot.q_max < np.pi)),
    )


def _solve_block(
    T: F64,
    robot: RobotDescription,
    singular_tol: float,
    q: F64,
    valid: NDArray[np.bool_],
    singular: NDArray[np.bool_],
    near: NDArray[np.bool_],
) -> None:
    """Solve m poses (m, 4, 4) into ``q`` (m, 2, 2, 2, 6) and the flags (m, 2, 2[, 2]).

    Intermediate arrays are laid out branch-major, ``(shoulder[, wrist[, elbow]], m)``, so
    every operation runs on contiguous memory. The branches differ only in signs: the
    second wrist branch has ``θ5 → -θ5``, ``θ6 → θ6 + π`` and so ``x4 → -x4``
    (``θ234 → θ234 + π``); the second elbow branch has ``sin θ3 → -sin θ3``. Sines and
    cosines come from the geometry (never sin/cos of an angle just computed), and each
    angle is one ``atan2``/``arccos`` in [-π, π], except θ4 (a difference, wrapped); -π
    becomes π at the end.
    """
    d1, d4, d5, d6, a2, a3, _ = _params(robot)
    m = T.shape[0]
    M = np.ascontiguousarray(T[:, :3].reshape(m, 12).T)  # M[4 r + c] = T[:, r, c]
    x6x, x6y, x6z = M[0], M[4], M[8]
    y6x, y6y, y6z = M[1], M[5], M[9]
    z6x, z6y, z6z = M[2], M[6], M[10]

    # 1. shoulder (2, m): R sin(θ1 - ψ) = d4 on the wrist point p05 = p - d6·z6; sine and
    # cosine of θ1 = ψ + atan2(d4, ±√(R² - d4²)) by the angle-sum formulas.
    x = M[3] - d6 * z6x
    y = M[7] - d6 * z6y
    pz = M[11] - d6 * z6z - d1  # p05's height above the shoulder
    r2 = x * x + y * y
    disc = r2 - d4 * d4
    reach_shoulder = disc >= -_REACH_SLACK
    root2 = np.maximum(disc, 0.0)
    root = np.sqrt(root2)
    inv = np.sqrt(r2 * (root2 + d4 * d4))
    np.maximum(inv, 1e-300, out=inv)
    np.divide(1.0, inv, out=inv)
    xr, yr = x * root, y * root
    xd, yd = x * d4, y * d4
    c1 = np.empty((2, m))
    s1 = np.empty((2, m))
    np.subtract(xr, yd, out=c1[0])
    np.add(xr, yd, out=c1[1])
    np.negative(c1[1], out=c1[1])
    np.add(yr, xd, out=s1[0])
    np.subtract(xd, yr, out=s1[1])
    c1 *= inv
    s1 *= inv
    th1 = _atan2(s1, c1, np.empty((2, m)))

    # 2. wrist (2, m): z1 = (s1, -c1, 0) seen from the flange is (c6 s5, -s6 s5, c5).
    zx = _mul_sub(x6x, s1, x6y, c1)
    zy = _mul_sub(y6x, s1, y6y, c1)
    c5 = _mul_sub(z6x, s1, z6y, c1)
    _clip_unit(c5)
    s5 = np.sqrt(zx * zx + zy * zy)  # |sin θ5|, the first wrist branch's sin θ5
    th5 = np.empty((2, 2, m))
    _atan2(s5, c5, th5[:, 0])
    np.negative(th5[:, 0], out=th5[:, 1])
    th6 = np.empty((2, 2, m))
    s6 = np.negative(zy)
    _atan2(s6, zx, th6[:, 0])
    _shift_by_pi(th6[:, 0], th6[:, 1])
    inv5 = np.maximum(s5, 1e-300)
    np.divide(1.0, inv5, out=inv5)
    c6 = zx * inv5
    s6 *= inv5
    exact = s5 < _WRIST_EXACT
    any_exact = bool(exact.any())
    if any_exact:
        th6e = _th6_at_wrist_singularity(M, s1, c1, robot)[exact]
        th6[:, 0][exact] = wrap_to_pi(th6e)
        th6[:, 1][exact] = th6[:, 0][exact]  # both wrist branches share θ6 there
        c6[exact], s6[exact] = np.cos(th6e), np.sin(th6e)

    # Arm-plane components (radial along (c1, s1, 0); vertical) of p05, x6, y6, z6.
    ap = _mul_add(x, c1, y, s1)
    ax = _mul_add(x6x, c1, x6y, s1)
    ay = _mul_add(y6x, c1, y6y, s1)
    az = _mul_add(z6x, c1, z6y, s1)
    # Wrist-1 centre p04 = p05 + d5 (s6 x6 + c6 y6) in the arm plane (2, 2, m).
    wr = _mul_add(s6, ax, c6, ay)
    wr *= d5
    wz = _mul_add(s6, x6z, c6, y6z)
    wz *= d5
    px = np.empty((2, 2, m))
    py = np.empty((2, 2, m))
    np.add(ap, wr, out=px[:, 0])
    np.subtract(ap, wr, out=px[:, 1])
    np.add(pz, wz, out=py[:, 0])
    np.subtract(pz, wz, out=py[:, 1])
    # θ234 from x4 = c5 c6 x6 - c5 s6 y6 - s5 z6.
    gx = _mul_sub(c6, ax, s6, ay)
    gz = _mul_sub(c6, x6z, s6, y6z)
    X = _mul_sub(c5, gx, s5, az)
    Z = _mul_sub(c5, gz, s5, z6z)
    th234 = np.empty((2, 2, m))
    _atan2(Z, X, th234[:, 0])
    _shift_by_pi(th234[:, 0], th234[:, 1])
    if any_exact:  # the second wrist branch keeps θ6, so only s5 changes sign
        px[:, 1][exact] = px[:, 0][exact]
        py[:, 1][exact] = py[:, 0][exact]
        z6zb = np.broadcast_to(z6z, exact.shape)
        Xe = c5[exact] * gx[exact] + s5[exact] * az[exact]
        Ze = c5[exact] * gz[exact] + s5[exact] * z6zb[exact]
        th234[:, 1][exact] = _atan2(Ze, Xe, np.empty_like(Xe))

    # 3. planar 2R (2, 2, m): cos θ3 from |p04 - p01|, θ2 as one composed atan2, θ4 last.
    c3 = _mul_add(px, px, py, py)
    c3 -= a2 * a2 + a3 * a3
    c3 *= 1.0 / (2.0 * a2 * a3)
    # The wrist-1 centre carries θ6's rounding (~ε/|sin θ5|) times d5; allow for it.
    slack = inv5 * (8.0 * _EPS * d5 * (abs(a2) + abs(a3)) / abs(a2 * a3))
    np.minimum(slack, _ELBOW_SLACK_MAX, out=slack)
    slack += 1.0 + _REACH_SLACK
    ac3 = np.abs(c3)
    reach_elbow = ac3 <= slack[:, None]
    # |sin θ3| < tol ⇔ | |cos θ3| - 1 | ≲ tol²/2; measured on the unclipped value so a branch
    # that only just fails to exist still marks the pose as at the elbow singularity.
    ac3 -= 1.0
    near_elbow = np.abs(ac3, out=ac3) < max(0.5 * singular_tol**2, 1e-8)
    _clip_unit(c3)
    s3 = 1.0 - c3
    s3 *= 1.0 + c3
    np.sqrt(s3, out=s3)
    ok = reach_elbow & reach_shoulder  # (2, 2, m), the same for both elbow branches
    close = s3 < singular_tol
    close &= reach_elbow
    close |= near_elbow
    close |= (s5 < singular_tol)[:, None]
    close |= root < singular_tol
    close &= reach_shoulder
    nan_add = None if ok.all() else np.where(ok, 0.0, np.nan)
    if nan_add is not None:
        c3 += nan_add  # θ2, θ3 and θ4 of missing branches become NaN from here
    th3 = np.empty((2, 2, 2, m))
    np.arccos(c3, out=th3[:, :, 0])
    np.negative(th3[:, :, 0], out=th3[:, :, 1])
    # θ2 = atan2(py, px) - atan2(a3 s3, a2 + a3 c3), composed into one atan2.
    A = a3 * c3
    A += a2
    B = a3 * s3
    pa, pb = py * A, px * B
    xa, yb = px * A, py * B
    sy = np.empty((2, 2, 2, m))
    cx = np.empty((2, 2, 2, m))
    np.subtract(pa, pb, out=sy[:, :, 0])
    np.add(pa, pb, out=sy[:, :, 1])
    np.add(xa, yb, out=cx[:, :, 0])
    np.subtract(xa, yb, out=cx[:, :, 1])
    th2 = _atan2(sy, cx, sy)
    th4 = np.subtract(th234[:, :, None], th2, out=cx)
    th4 -= th3
    _wrap_inplace(th4)

    # Pose-major outputs (θ1, θ5 and θ6 repeated over the branches that share them).
    buf = np.empty((2, 2, 2, m))
    nan4 = None if nan_add is None else nan_add[:, :, None]
    for j, th in enumerate((th1[:, None, None], th2, th3, th4, th5[:, :, None], th6[:, :, None])):
        if th.shape != buf.shape:
            if nan4 is None:
                np.copyto(buf, th)
            else:
                np.add(th, nan4, out=buf)
            th = buf
        q[..., j] = th.transpose(3, 0, 1, 2)
    at_minus_pi = q == -np.pi  # every angle in (-π, π]
    if at_minus_pi.any():
        q[at_minus_pi] = np.pi
    _per_elbow_branch(ok, valid)
    near.reshape(m, 4)[...] = close.reshape(4, m).T
    _per_elbow_branch(ok & close, singular)


def _mul_add(a: F64, b: F64, c: F64, d: F64) -> F64:
    """``a·b + c·d`` in a new array (one temporary besides it)."""
    out = a * b
    out += c * d
    return out


def _mul_sub(a: F64, b: F64, c: F64, d: F64) -> F64:
    """``a·b − c·d`` in a new array (one temporary besides it)."""
    out = a * b
    out -= c * d
    return out


def _per_elbow_branch(flags: NDArray[np.bool_], out: NDArray[np.bool_]) -> None:
    """Copy flags (2, 2, m) to both elbow branches of ``out`` (m, 2, 2, 2).

    The two elbow branches are adjacent bytes of ``out``: one uint16 holding ``flag·0x0101``
    writes both.
    """
    m = flags.shape[-1]
    np.multiply(flags.reshape(4, m).T, np.uint16(0x0101), out=out.reshape(m, 8).view(np.uint16))


def _clip_unit(a: F64) -> None:
    """Clip into [-1, 1] in place (two ufunc calls; ``np.clip`` costs more on small arrays)."""
    np.minimum(a, 1.0, out=a)
    np.maximum(a, -1.0, out=a)


def _atan2(y: F64, x: F64, out: F64) -> F64:
    """``atan2(y, x)`` in [-π, π] into ``out`` (may be ``y``).

    numpy's arctan2 has no vectorised loop; on large blocks ``arctan(y / x)`` plus the
    quadrant term (``signbit`` also catches x = -0.0) is 1.8x faster and agrees to 1 ulp
    (y = x = 0 gives NaN there: no caller reaches that for a branch that exists). Small
    blocks, where the calls' overhead dominates, use arctan2.
    """
    if out.size < _SMALL_BLOCK:
        return np.arctan2(y, x, out=out)
    corr = np.copysign(np.pi, y)
    corr *= np.signbit(x)
    with np.errstate(divide="ignore", invalid="ignore"):
        np.divide(y, x, out=out)
    np.arctan(out, out=out)
    out += corr
    return out


def _shift_by_pi(a: F64, out: F64) -> None:
    """``out = a ± π`` in [-π, π] for ``a`` in [-π, π] (the angle of the opposite vector)."""
    np.copysign(np.pi, a, out=out)
    np.subtract(a, out, out=out)


def _th6_at_wrist_singularity(M: F64, s1: F64, c1: F64, robot: RobotDescription) -> F64:
    """θ6 (2, m) for an exact wrist singularity, where only θ4 + θ6 is determined.

    The wrist-1 centre then lies on a circle of radius d5 about ``p05`` in the arm plane;
    pick the θ6 that puts it at the distance from the shoulder where the elbow is at 90°
    (``|P|² = a2² + a3²``), so the arm subproblem is as well-conditioned as possible.

    Args:
        M: The poses' top three rows (12, m), ``M[4 r + c] = T[:, r, c]``.
        s1: sin θ1 (2, m) of both shoulder branches.
        c1: cos θ1 (2, m).
        robot: Arm description.
    """
    d1, d5, d6 = float(robot.d[0]), float(robot.d[4]), float(robot.d[5])
    a2, a3 = float(robot.a[1]), float(robot.a[2])
    p05 = (M[3] - d6 * M[2], M[7] - d6 * M[6], M[11] - d6 * M[10])

    def plane(v: tuple[F64, F64, F64], z0: float = 0.0) -> tuple[F64, F64]:
        return v[0] * c1 + v[1] * s1, v[2] - z0 + 0 * c1

    P = plane(p05, d1)
    u, v = plane((M[0], M[4], M[8])), plane((M[1], M[5], M[9]))
    Pu = P[0] * u[0] + P[1] * u[1]
    Pv = P[0] * v[0] + P[1] * v[1]
    A = P[0] ** 2 + P[1] ** 2 + d5**2
    B = 2.0 * d5 * np.hypot(Pu, Pv)
    phi = np.arctan2(Pu, Pv)
    ratio = np.divide(a2**2 + a3**2 - A, B, out=np.zeros_like(B), where=B > 1e-12)
    return np.asarray(phi + np.arccos(np.clip(ratio, -1.0, 1.0)))
