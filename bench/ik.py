"""Batched analytic IK: the present ``ik_flange`` against the previous implementation.

The previous implementation (one numpy expression per step on (N, 2, 2, 2[, 6]) arrays, sin/cos
of every angle it had just computed and a final wrap of all 48 angles per pose) is kept
below as :func:`reference_ik_flange`; both are timed on the same poses in the same run, and
their answers are compared. A per-pose loop over ``ik_flange`` and over the C++
``ur_analytic_ik`` (when installed) are timed too.

Run: ``.venv/bin/python bench/ik.py`` (prints a table, writes bench/results/ik.json).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from backend.core.arrays import F64
from backend.core.transforms import make_T, so3_exp
from backend.robot import UR10E, IKResult, IKStatus, RobotDescription, fk, ik_flange

RESULTS = Path(__file__).parent / "results" / "ik.json"


def _wrap_to_pi_mod(q: F64) -> F64:
    return np.pi - np.mod(np.pi - q, 2.0 * np.pi)


def reference_ik_flange(
    T: F64, *, robot: RobotDescription = UR10E, singular_tol: float = 1e-6
) -> IKResult:
    """The previous ``backend.robot.ik.ik_flange`` (kept as the benchmark's reference).

    Args:
        T: Flange poses (N, 4, 4) in the base frame [m].
        robot: Arm description.
        singular_tol: As in :func:`backend.robot.ik_flange`.

    Returns:
        The same :class:`IKResult` fields, computed the previous way.
    """
    T = np.asarray(T, dtype=np.float64).reshape(-1, 4, 4)
    d1, d4, d5, d6 = (float(robot.d[i]) for i in (0, 3, 4, 5))
    a2, a3 = float(robot.a[1]), float(robot.a[2])
    x6, y6, z6, p = T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3]
    n = T.shape[0]

    p05 = p - d6 * z6
    disc = p05[:, 0] ** 2 + p05[:, 1] ** 2 - d4**2
    reach_shoulder = disc >= -1e-10
    root = np.sqrt(np.maximum(disc, 0.0))
    psi = np.arctan2(p05[:, 1], p05[:, 0])
    sign2 = np.array([1.0, -1.0])
    th1 = psi[:, None] + np.arctan2(d4, sign2[None, :] * root[:, None])
    s1, c1 = np.sin(th1), np.cos(th1)

    def comp(v: F64) -> F64:
        return v[:, 0, None] * s1 - v[:, 1, None] * c1

    zx, zy, c5 = comp(x6), comp(y6), np.clip(comp(z6), -1.0, 1.0)
    s5_abs = np.hypot(zx, zy)
    s5 = sign2[None, None, :] * s5_abs[:, :, None]
    th5 = np.arctan2(s5, c5[:, :, None])
    c5b = np.broadcast_to(c5[:, :, None], s5.shape)
    th6 = np.arctan2(-sign2[None, None, :] * zy[:, :, None], sign2[None, None, :] * zx[:, :, None])
    exact = s5_abs < 1e-12
    if np.any(exact):
        th6 = np.where(
            exact[:, :, None], _reference_th6(p05, x6, y6, s1, c1, robot)[:, :, None], th6
        )
    s6, c6 = np.sin(th6), np.cos(th6)

    def e(v: F64) -> F64:
        return v[:, None, None, :]

    S6, C6, S5, C5 = s6[..., None], c6[..., None], s5[..., None], c5b[..., None]
    p04 = e(p05) + d5 * (S6 * e(x6) + C6 * e(y6))
    x4 = C5 * C6 * e(x6) - C5 * S6 * e(y6) - S5 * e(z6)
    C1, S1 = c1[:, :, None], s1[:, :, None]
    px = p04[..., 0] * C1 + p04[..., 1] * S1
    py = p04[..., 2] - d1
    c3 = (px**2 + py**2 - a2**2 - a3**2) / (2.0 * a2 * a3)
    reach_elbow = np.abs(c3) <= 1.0 + 1e-10
    near_elbow = np.abs(np.abs(c3) - 1.0) < max(0.5 * singular_tol**2, 1e-8)
    c3 = np.clip(c3, -1.0, 1.0)
    s3_abs = np.sqrt((1.0 - c3) * (1.0 + c3))
    s3 = sign2 * s3_abs[..., None]
    c3b = c3[..., None]
    th3 = np.arctan2(s3, c3b)
    th2 = np.arctan2(py, px)[..., None] - np.arctan2(a3 * s3, a2 + a3 * c3b)
    th234 = np.arctan2(x4[..., 2], x4[..., 0] * C1 + x4[..., 1] * S1)
    th4 = th234[..., None] - th2 - th3

    shape = (n, 2, 2, 2)
    q8: F64 = np.empty((*shape, 6))
    q8[..., 0] = th1[:, :, None, None]
    q8[..., 1] = th2
    q8[..., 2] = th3
    q8[..., 3] = th4
    q8[..., 4] = th5[..., None]
    q8[..., 5] = th6[..., None]
    q: F64 = _wrap_to_pi_mod(q8).reshape(n, 8, 6)
    valid = np.broadcast_to(
        reach_shoulder[:, None, None, None] & reach_elbow[..., None], shape
    ).reshape(n, 8)
    if np.any(robot.q_min > -np.pi) or np.any(robot.q_max < np.pi):
        valid &= np.all((q >= robot.q_min) & (q <= robot.q_max), axis=-1)
    q[~valid] = np.nan
    near = reach_shoulder[:, None, None, None] & (
        (root[:, None, None, None] < singular_tol)
        | (s5_abs[:, :, None, None] < singular_tol)
        | (reach_elbow & (s3_abs < singular_tol))[..., None]
        | near_elbow[..., None]
    )
    near = np.broadcast_to(near, shape).reshape(n, 8)
    status = np.full(n, IKStatus.OK, dtype=np.int8)
    status[near.any(axis=1)] = IKStatus.SINGULAR
    status[~valid.any(axis=1)] = IKStatus.UNREACHABLE
    return IKResult(q=q, valid=valid, status=status, singular=near & valid)


def _reference_th6(p05: F64, x6: F64, y6: F64, s1: F64, c1: F64, robot: RobotDescription) -> F64:
    d1, d5 = float(robot.d[0]), float(robot.d[4])
    a2, a3 = float(robot.a[1]), float(robot.a[2])

    def plane(v: F64, z0: float = 0.0) -> tuple[F64, F64]:
        return v[:, 0, None] * c1 + v[:, 1, None] * s1, v[:, 2, None] - z0 + 0 * c1

    P = plane(p05, d1)
    u, v = plane(x6), plane(y6)
    Pu = P[0] * u[0] + P[1] * u[1]
    Pv = P[0] * v[0] + P[1] * v[1]
    A = P[0] ** 2 + P[1] ** 2 + d5**2
    B = 2.0 * d5 * np.hypot(Pu, Pv)
    phi = np.arctan2(Pu, Pv)
    ratio = np.divide(a2**2 + a3**2 - A, B, out=np.zeros_like(B), where=B > 1e-12)
    out: F64 = phi + np.arccos(np.clip(ratio, -1.0, 1.0))
    return out


def random_poses(n: int, seed: int) -> F64:
    """Arbitrary flange poses (n, 4, 4): positions uniform in a 2.8 m cube, random rotations."""
    rng = np.random.default_rng(seed)
    return make_T(so3_exp(rng.normal(size=(n, 3)) * 2.0), rng.uniform(-1.4, 1.4, (n, 3)))


def compare(new: IKResult, ref: IKResult) -> dict[str, Any]:
    """How far two IK answers for the same poses are apart.

    Returns:
        ``flags_equal`` (valid, status and singular identical), ``max_abs_diff`` [rad] over
        the valid branches, ``max_abs_diff_conditioned`` (the largest difference where
        |sin θ3| and |sin θ5| ≥ 1e-3) and ``max_diff_times_sin3_sin5`` (differences scaled by
        the conditioning of the elbow and wrist: rounding is amplified by 1/|sin θ|).
    """
    flags = bool(
        np.array_equal(new.valid, ref.valid)
        and np.array_equal(new.status, ref.status)
        and np.array_equal(new.singular, ref.singular)
    )
    v = new.valid & ref.valid
    d = np.abs(new.q - ref.q)[v].max(axis=-1)
    s3, s5 = np.abs(np.sin(ref.q[v][:, 2])), np.abs(np.sin(ref.q[v][:, 4]))
    s = s3 * s5
    well = (s3 >= 1e-3) & (s5 >= 1e-3)
    return {
        "flags_equal": flags,
        "max_abs_diff": float(d.max()) if d.size else 0.0,
        "max_abs_diff_conditioned": float(d[well].max()) if well.any() else 0.0,
        "max_diff_times_sin3_sin5": float((d * np.minimum(s, 1.0)).max()) if d.size else 0.0,
    }


def run(
    n_batch: int = 100_000, n_loop: int = 2_000, seed: int = 0, repeats: int = 5
) -> dict[str, Any]:
    """Time IK on random reachable poses, present against previous implementation.

    Args:
        n_batch: Poses solved in one batched call.
        n_loop: Poses solved one call each (the first of the same poses).
        seed: Seed of the random configurations and poses.
        repeats: Alternating timed runs of each batched implementation (best kept).

    Returns:
        Rates [poses/s], ratios, the agreement of the two implementations and the worst FK
        residual of all returned solutions.
    """
    rng = np.random.default_rng(seed)
    T = fk(rng.uniform(UR10E.q_min, UR10E.q_max, (n_batch, 6)))
    t_new, t_ref = [], []
    for _ in range(repeats):  # alternate, so load from elsewhere hits both alike
        t0 = time.perf_counter()
        ik_flange(T)
        t_new.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        reference_ik_flange(T)
        t_ref.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    for k in range(n_loop):
        ik_flange(T[k])
    t_loop = time.perf_counter() - t0
    res = ik_flange(T)
    Ts = np.repeat(T, 8, axis=0)[res.valid.reshape(-1)]
    err = float(np.abs(fk(res.q[res.valid]) - Ts).max())
    T_any = random_poses(n_batch, seed + 1)
    out: dict[str, Any] = {
        "n_batch": n_batch,
        "n_loop": n_loop,
        "batched_poses_per_s": n_batch / min(t_new),
        "reference_batched_poses_per_s": n_batch / min(t_ref),
        "loop_poses_per_s": n_loop / t_loop,
        "max_fk_residual": err,
        "mean_solutions_per_pose": float(res.valid.sum(axis=1).mean()),
        "agreement_fk_poses": compare(res, reference_ik_flange(T)),
        "agreement_random_poses": compare(ik_flange(T_any), reference_ik_flange(T_any)),
    }
    out["ratio_to_reference"] = out["batched_poses_per_s"] / out["reference_batched_poses_per_s"]
    out["ratio"] = out["batched_poses_per_s"] / out["loop_poses_per_s"]
    try:
        import ur_analytic_ik

        Tc = [np.ascontiguousarray(t) for t in T[:n_loop]]
        t0 = time.perf_counter()
        for t in Tc:
            ur_analytic_ik.ur10e.inverse_kinematics(t)
        out["ur_analytic_ik_loop_poses_per_s"] = n_loop / (time.perf_counter() - t0)
    except ImportError:
        pass
    return out


def main() -> None:
    out = run()
    rows = [
        ("batched ik_flange", out["batched_poses_per_s"]),
        ("batched previous ik_flange (reference)", out["reference_batched_poses_per_s"]),
        ("per-pose ik_flange loop", out["loop_poses_per_s"]),
    ]
    if "ur_analytic_ik_loop_poses_per_s" in out:
        rows.append(("per-pose ur_analytic_ik (C++) loop", out["ur_analytic_ik_loop_poses_per_s"]))
    print(f"{'method':<42}{'poses/s':>14}")
    for name, rate in rows:
        print(f"{name:<42}{rate:>14,.0f}")
    print(
        f"batched / previous: {out['ratio_to_reference']:.2f}x; batched / loop: "
        f"{out['ratio']:.0f}x; max FK residual {out['max_fk_residual']:.1e}"
    )
    for key in ("agreement_random_poses", "agreement_fk_poses"):
        a = out[key]
        print(
            f"{key}: flags equal {a['flags_equal']}, max |dq| {a['max_abs_diff']:.1e} "
            f"(|sin q3|, |sin q5| >= 1e-3: {a['max_abs_diff_conditioned']:.1e}; "
            f"max |dq|·|sin q3 sin q5| {a['max_diff_times_sin3_sin5']:.1e})"
        )
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
