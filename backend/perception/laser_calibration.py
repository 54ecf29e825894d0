"""Laser-mount and tcp calibration against a flat plane (thesis ch. 3.3).

The robot shows the tool's laser distance sensors a flat plane at several orientations.
Beam i leaves its origin ``o_i`` (flange frame) along the unit direction ``d_i``; at flange
pose ``(R_k, t_k)`` its reading ``r_ki`` puts the point ``R_k (o_i + d_i r_ki) + t_k`` on
the plane ``n · p = c``. Least squares on that coplanarity over every reading, with the
plane's ``n`` and ``c`` unknown too, gives each beam's origin and direction; the
covariance of the fit (scaled by the measured residual) tells whether the poses
determine them. Tilts of a few degrees leave the lasers' common shift along the tool axis
(with the plane's offset) almost free, and a beam's origin is an extrapolation 30 mm
behind its ±5 mm measuring window: the tool must be tilted by 25–45°, one beam at a time
in its window, with a few hundred readings in all.

The tcp then comes from flush contacts with the same plane (the probe face pressed flat
at the nominal force): its axis is the plane normal seen from the flange, its offset
along the axis puts it on the plane. A flat face on a plane cannot show the tcp's
lateral offset; that part keeps its nominal value.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from backend.core.arrays import F64
from backend.core.transforms import make_T, so3_exp

from .handeye import CalibrationError

MIN_READINGS = 6
"""In-window readings each beam needs."""
MAX_ORIGIN_SD_M = 1e-4
"""A beam origin's predicted σ [m] above which the poses are called degenerate."""
MAX_DIRECTION_SD_RAD = float(np.radians(0.2))
"""A beam direction's predicted σ [rad] above which the poses are called degenerate."""
MIN_CONTACTS = 3


@dataclass(frozen=True)
class LaserPlaneView:
    """One pose of the laser calibration.

    Attributes:
        T_base_flange: Flange pose (4, 4) in the base frame (forward kinematics).
        distances_m: Laser readings (L,) [m]; NaN where a beam returned nothing.
    """

    T_base_flange: F64
    distances_m: F64


@dataclass(frozen=True)
class LaserCalibration:
    """The lasers' mounts and the plane they were measured against.

    Attributes:
        T_flange_laser: Laser frames (L, 4, 4) on the flange, beam along +z (the roll about
            the beam, which no reading shows, is the nominal one).
        n_base: Unit plane normal (3,) in the base frame, toward the robot.
        c_m: Plane offset [m]: ``n_base · p = c_m`` on the plane.
        residual_rms_m: RMS distance [m] of the measured points from the plane.
        nominal_rms_m: The same with the nominal mounts (the plane refitted to them).
        origin_sd_m: Predicted σ (L,) [m] of each origin (largest axis).
        direction_sd_rad: Predicted σ (L,) [rad] of each direction.
        n_readings: In-window readings (L,) used per beam.
    """

    T_flange_laser: F64
    n_base: F64
    c_m: float
    residual_rms_m: float
    nominal_rms_m: float
    origin_sd_m: F64
    direction_sd_rad: F64
    n_readings: F64


@dataclass(frozen=True)
class TcpCalibration:
    """The tcp from flush contacts with the plane.

    Attributes:
        T_flange_tcp: Tool centre point (4, 4) on the flange.
        residual_rms_m: RMS distance [m] of the contacts' tcp from the plane.
    """

    T_flange_tcp: F64
    residual_rms_m: float


def _points(Tf: F64, o: F64, d: F64, r: F64) -> F64:
    """Base-frame points (M, 3) of readings r (M,) on beams (M, 3) at poses (M, 4, 4)."""
    q = o + d * r[:, None]
    return np.asarray(np.einsum("mij,mj->mi", Tf[:, :3, :3], q) + Tf[:, :3, 3], dtype=np.float64)


def _fit_plane(p: F64, toward: F64) -> tuple[F64, float, float]:
    """Plane ``(n, c, rms)`` through points (M, 3), n oriented toward the point ``toward``."""
    m = p.mean(axis=0)
    n = np.linalg.svd(p - m)[2][2]
    if n @ (toward - m) < 0:
        n = -n
    dist = (p - m) @ n
    return n, float(n @ m), float(np.sqrt(np.mean(dist**2)))


def calibrate_lasers(
    views: Sequence[LaserPlaneView],
    T_flange_laser_nominal: F64,
    *,
    accuracy_m: float = 1e-5,
    min_readings: int = MIN_READINGS,
    max_origin_sd_m: float = MAX_ORIGIN_SD_M,
    max_direction_sd_rad: float = MAX_DIRECTION_SD_RAD,
) -> LaserCalibration:
    """Each laser's origin and direction from readings of a plane (see the module).

    Args:
        views: Poses with their readings.
        T_flange_laser_nominal: Nominal laser frames (L, 4, 4) (start of the fit).
        accuracy_m: The sensors' 1σ range noise [m]; the covariance is scaled by the larger
            of it and the fit's residual.
        min_readings: In-window readings each beam needs.
        max_origin_sd_m: Largest acceptable predicted σ of an origin [m].
        max_direction_sd_rad: Largest acceptable predicted σ of a direction [rad].

    Raises:
        CalibrationError: A beam has too few readings, or the poses leave a mount
            undetermined (degenerate: too little tilt or too little variety).
    """
    from scipy.optimize import least_squares

    T0 = np.asarray(T_flange_laser_nominal, dtype=np.float64)
    L = len(T0)
    if not views:
        raise CalibrationError("laser calibration needs views; got none", field="views")
    Tf_all = np.stack([np.asarray(v.T_base_flange, dtype=np.float64) for v in views])
    r_all = np.stack([np.asarray(v.distances_m, dtype=np.float64) for v in views])
    if r_all.shape != (len(views), L):
        raise CalibrationError(
            f"each view needs {L} laser readings; got shape {r_all.shape[1:]}", field="views"
        )
    ok = np.isfinite(r_all)
    counts = ok.sum(axis=0)
    if (counts < min_readings).any():
        bad = ", ".join(f"laser {i}: {int(c)}" for i, c in enumerate(counts) if c < min_readings)
        raise CalibrationError(
            f"too few poses: each laser needs at least {min_readings} in-window readings of "
            f"the plane ({bad})",
            field="views",
        )
    k_idx, i_idx = np.nonzero(ok)
    Tf, r = Tf_all[k_idx], r_all[k_idx, i_idx]
    toward = Tf_all[:, :3, 3].mean(axis=0)

    p_nom = _points(Tf, T0[i_idx, :3, 3], T0[i_idx, :3, 2], r)
    n0, c0, nominal_rms = _fit_plane(p_nom, toward)
    # the plane's normal is turned by a small rotation about two axes perpendicular to n0
    e1 = np.cross(n0, [1.0, 0.0, 0.0] if abs(n0[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n0, e1)

    def unpack(x: F64) -> tuple[F64, F64, F64, float]:
        o = T0[:, :3, 3] + x[: 3 * L].reshape(L, 3)
        ab = x[3 * L : 5 * L].reshape(L, 2)
        R = np.stack([T0[i, :3, :3] @ so3_exp([ab[i, 0], ab[i, 1], 0.0]) for i in range(L)])
        n = so3_exp(x[5 * L] * e1 + x[5 * L + 1] * e2) @ n0
        return o, R, n, float(c0 + x[5 * L + 2])

    def fun(x: F64) -> F64:
        o, R, n, c = unpack(x)
        p = _points(Tf, o[i_idx], R[i_idx, :, 2], r)
        return np.asarray(p @ n - c, dtype=np.float64)

    sol = least_squares(fun, np.zeros(5 * L + 3), method="lm", xtol=1e-14, ftol=1e-14)
    o, R, n, c = unpack(sol.x)
    res = fun(sol.x)
    rms = float(np.sqrt(np.mean(res**2)))
    dof = max(len(res) - len(sol.x), 1)
    sigma = max(float(np.sqrt(np.sum(res**2) / dof)), accuracy_m)
    JtJ = sol.jac.T @ sol.jac
    try:
        cov = np.linalg.inv(JtJ) * sigma**2
        var = np.diag(cov)
    except np.linalg.LinAlgError:
        var = np.full(len(sol.x), np.inf)
    if not np.all(np.isfinite(var)) or (var < 0).any():
        var = np.full(len(sol.x), np.inf)
    o_sd = np.sqrt(var[: 3 * L].reshape(L, 3).max(axis=1))
    d_sd = np.sqrt(var[3 * L : 5 * L].reshape(L, 2).max(axis=1))
    if (o_sd > max_origin_sd_m).any() or (d_sd > max_direction_sd_rad).any():
        worst = int(np.argmax(np.maximum(o_sd / max_origin_sd_m, d_sd / max_direction_sd_rad)))
        raise CalibrationError(
            f"degenerate poses: they leave laser {worst}'s mount undetermined (predicted σ "
            f"{o_sd[worst] * 1e3:.3g} mm, {np.degrees(d_sd[worst]):.3g}°; allowed "
            f"{max_origin_sd_m * 1e3:g} mm, {np.degrees(max_direction_sd_rad):g}°): tilt the "
            "tool by 25–45° about several axes, each beam in its window, with more readings",
            field="views",
        )
    T = np.stack([make_T(R[i], o[i]) for i in range(L)])
    return LaserCalibration(T, n, c, rms, nominal_rms, o_sd, d_sd, counts.astype(np.float64))


def calibrate_tcp(
    T_base_flange_contact: F64, n_base: F64, c_m: float, T_flange_tcp_nominal: F64
) -> TcpCalibration:
    """The tcp from flush contacts with the plane ``n_base · p = c_m`` (see the module).

    Args:
        T_base_flange_contact: Flange poses (M, 4, 4) with the probe face pressed flat on
            the plane at the nominal force, turned about the tool axis between contacts.
        n_base: Unit plane normal (3,), toward the robot (:class:`LaserCalibration`).
        c_m: Plane offset [m].
        T_flange_tcp_nominal: Nominal tcp (4, 4); its lateral offset is kept.

    Raises:
        CalibrationError: Fewer than :data:`MIN_CONTACTS` contacts.
    """
    Tc = np.asarray(T_base_flange_contact, dtype=np.float64).reshape(-1, 4, 4)
    if len(Tc) < MIN_CONTACTS:
        raise CalibrationError(
            f"tcp calibration needs at least {MIN_CONTACTS} contacts; got {len(Tc)}",
            field="contacts",
        )
    n = np.asarray(n_base, dtype=np.float64)
    z = np.einsum("mji,j->mi", Tc[:, :3, :3], -n).mean(axis=0)  # into the part, flange frame
    z /= np.linalg.norm(z)
    T0 = np.asarray(T_flange_tcp_nominal, dtype=np.float64)
    z0 = T0[:3, 2]
    axis = np.cross(z0, z)
    s = float(np.linalg.norm(axis))
    turn = so3_exp(axis / s * np.arcsin(min(s, 1.0))) if s > 1e-12 else np.eye(3)
    R = turn @ T0[:3, :3]
    p_lat = T0[:3, 3] - (T0[:3, 3] @ z) * z
    a = np.einsum("i,mij,j->m", n, Tc[:, :3, :3], z)  # ≈ −1 at each contact
    b = c_m - Tc[:, :3, 3] @ n - np.einsum("i,mij,j->m", n, Tc[:, :3, :3], p_lat)
    along = float(a @ b / (a @ a))
    res = a * along - b
    return TcpCalibration(make_T(R, p_lat + along * z), float(np.sqrt(np.mean(res**2))))


__all__ = [
    "MAX_DIRECTION_SD_RAD",
    "MAX_ORIGIN_SD_M",
    "MIN_CONTACTS",
    "MIN_READINGS",
    "LaserCalibration",
    "LaserPlaneView",
    "TcpCalibration",
    "calibrate_lasers",
    "calibrate_tcp",
]
