"""Probe contact bookkeeping: normal forces from MuJoCo, friction applied outside the solver.

Why friction is not left to MuJoCo's solver: its convex (soft, Anitescu-like) contact model
gives a sustained sliding contact a normal separation velocity of about μ·v_slip. A face
dragged at 30 mm/s with μ = 0.25 "levitates", loses contact every few milliseconds and
the normal force chatters between 0 and 2-3× its mean (measured: σ ≈ 19 N about 50 N,
even box on box). With frictionless contacts (condim 1) the same slide holds 50 N to
σ ≈ 0.03 N, so the tangential force is applied here as regularised Coulomb friction:

    f_t,i = -μ(p_i) · f_n,i · v_t,i / sqrt(|v_t,i|² + ε²)

at each contact i, using the normal forces of the previous physics step (1 ms lag) and the
probe's current slip velocity. The arm is kinematic, so friction cannot destabilise it;
it shows up in the wrench, which is what the friction map (SPEC §5.7) reads.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class ContactState:
    """Ground truth of the probe-part contact after a physics step (base frame, SI).

    Attributes:
        in_contact: True when any proxy of the probe face carries a normal force.
        normal_force_n: Sum of the normal forces [N] (≥ 0).
        friction_force_n: Magnitude of the summed friction force [N].
        penetration_m: Deepest interpenetration [m] (≥ 0; MuJoCo's soft contact).
        point_base: Centre of pressure (3,) [m]; NaN when not in contact.
        normal_base: Force-weighted surface normal (3,) pointing out of the part toward the
            probe; NaN when not in contact.
        points_base: Individual contact points (K, 3) [m] (midway through the penetration).
        forces_n: Normal force of each contact (K,) [N].
        probe_compression_m: Spring compression from rest [m].
        tcp_offset_m: Signed distance of the tcp from the centre of pressure along tool z
            [m] (> 0: the tcp lies beyond the surface, i.e. the probe is pushed in).
        collisions: Names of robot/tool geoms (other than the face) touching the environment.
    """

    in_contact: bool
    normal_force_n: float
    friction_force_n: float
    penetration_m: float
    point_base: F64
    normal_base: F64
    points_base: F64
    forces_n: F64
    probe_compression_m: float
    tcp_offset_m: float
    collisions: tuple[str, ...]


def _cross(a: F64, b: F64) -> F64:
    """Cross products (N, 3) of broadcastable (.., 3) arrays; np.cross is ~10x slower here."""
    return a[..., [1, 2, 0]] * b[..., [2, 0, 1]] - a[..., [2, 0, 1]] * b[..., [1, 2, 0]]


class ContactSolver:
    """Collects probe contacts after a control period and sets the friction for the next.

    Args:
        model: Compiled model.
        data: Its state.
        probe_body_id: Body carrying the face proxies.
        proxy_geom_ids: Geoms standing in for the face (M,).
        env_geom_ids: Part and obstacle geoms (E,).
        friction: μ, or a function of points (N, 3) [m] → (N,) μ.
        slip_eps_m_s: Regularisation speed ε [m/s].
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        *,
        probe_body_id: int,
        proxy_geom_ids: NDArray[np.int64],
        env_geom_ids: NDArray[np.int64],
        friction: float | Callable[[F64], F64],
        slip_eps_m_s: float,
    ) -> None:
        self.model = model
        self.data = data
        self.probe_body_id = probe_body_id
        self._is_proxy = np.zeros(model.ngeom, dtype=bool)
        self._is_proxy[proxy_geom_ids] = True
        self._is_env = np.zeros(model.ngeom, dtype=bool)
        self._is_env[env_geom_ids] = True
        self.friction = friction
        self.slip_eps = slip_eps_m_s
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))
        self.clear()

    def clear(self) -> None:
        """Forget the contacts (after a reset)."""
        self.collision_geoms: tuple[int, ...] = ()
        self._set_empty()

    def collect(self) -> None:
        """Read the probe's contacts and normal forces of the step just taken.

        Also sets the friction force (``xfrc_applied`` of the probe) for the next steps.
        """
        d = self.data
        n = d.ncon
        self.collision_geoms = ()
        if n == 0:
            self._set_empty()
            return
        c = d.contact
        g = c.geom
        isp = self._is_proxy[g]
        ise = self._is_env[g]
        probe = (isp[:, 0] & ise[:, 1]) | (isp[:, 1] & ise[:, 0])
        other = (ise[:, 0] ^ ise[:, 1]) & ~probe
        if other.any():
            robot_side = np.where(ise[other, 0], g[other, 1], g[other, 0])
            self.collision_geoms = tuple(sorted(set(robot_side.tolist())))
        idx = np.flatnonzero(probe)
        if len(idx) == 0:
            self._set_empty()
            return
        # The frame's first row points from geom1 to geom2; the force on geom2 is +f_n·n.
        sign = np.where(isp[idx, 1], 1.0, -1.0)
        self.normals = c.frame[idx, :3] * sign[:, None]
        self.points = c.pos[idx]
        self.dist = c.dist[idx]
        self.fn = np.maximum(d.efc_force[c.efc_address[idx]], 0.0)
        self._update_friction()

    def _set_empty(self) -> None:
        self.points = self.normals = self.f_friction = np.zeros((0, 3))
        self.fn = self.dist = np.zeros(0)
        self.data.xfrc_applied[self.probe_body_id] = 0.0

    def _update_friction(self) -> None:
        """Friction of the contacts just collected at the probe's current slip.

        The slip is that of the centre of pressure, tangential to the mean normal (the face
        is rigid, so contacts differ only by the spin ω × r, which is neglected: no
        torsional friction). Stored per contact (for the wrench) and as one force/torque at
        the probe's centre of mass in ``xfrc_applied``, held over the next control period.
        """
        d = self.data
        fn, pts = self.fn, self.points
        total = float(fn.sum())
        if total <= 0.0:
            self._set_empty()
            return
        cop = fn @ pts / total
        n = fn @ self.normals
        n /= np.sqrt(n @ n)
        mujoco.mj_jac(self.model, d, self._jacp, None, cop, self.probe_body_id)
        v = self._jacp @ d.qvel
        vt = v - (v @ n) * n
        vhat = vt / np.sqrt(vt @ vt + self.slip_eps**2)
        mu = self.friction(pts) if callable(self.friction) else self.friction
        w = -(mu * fn)
        self.f_friction = w[:, None] * vhat
        self.cop, self.n_mean = cop, n
        F = vhat * w.sum()
        xfrc = d.xfrc_applied[self.probe_body_id]
        xfrc[:3] = F
        # Torque about the body's centre of mass of the forces at the contacts.
        arm = (w @ pts) - w.sum() * d.xipos[self.probe_body_id]
        xfrc[3:] = _cross(arm, vhat)

    def wrench_tcp(self, T_base_tcp: F64) -> F64:
        """Wrench (6,) on the probe from the environment, about the tcp, in the tcp frame."""
        if len(self.fn) == 0:
            return np.zeros(6)
        f = self.fn[:, None] * self.normals + self.f_friction
        R, p = T_base_tcp[:3, :3], T_base_tcp[:3, 3]
        F = f.sum(axis=0)
        tau = _cross(self.points - p, f).sum(axis=0)
        return np.concatenate([R.T @ F, R.T @ tau])

    def state(self, T_base_tcp: F64, compression_m: float) -> ContactState:
        """Summary of the last step's contact (see :class:`ContactState`)."""
        names = tuple(
            mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}"
            for g in self.collision_geoms
        )
        total = float(self.fn.sum()) if len(self.fn) else 0.0
        if total <= 0.0:
            nan = np.full(3, np.nan)
            return ContactState(
                False, 0.0, 0.0, 0.0, nan, nan, self.points, self.fn, compression_m, np.nan, names
            )
        cop = (self.points * self.fn[:, None]).sum(axis=0) / total
        n = (self.normals * self.fn[:, None]).sum(axis=0)
        n /= np.linalg.norm(n)
        ff = self.f_friction.sum(axis=0) if len(self.f_friction) else np.zeros(3)
        tcp_offset = float(np.dot(T_base_tcp[:3, 3] - cop, T_base_tcp[:3, 2]))
        return ContactState(
            True,
            total,
            float(np.linalg.norm(ff)),
            float(max(0.0, -self.dist.min())),
            cop,
            n,
            self.points,
            self.fn,
            compression_m,
            tcp_offset,
            names,
        )
