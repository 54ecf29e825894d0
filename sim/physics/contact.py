"""Probe contact bookkeeping: normal forces from MuJoCo, friction applied outside the solver.

Why friction is not left to MuJoCo's solver: its convex (soft, Anitescu-like) contact model
gives a sustained sliding contact a normal separation velocity of about μ·v_slip. A face
dragged at 30 mm/s with μ = 0.25 "levitates", loses contact every few milliseconds and
the normal force chatters between 0 and 2-3× its mean (measured: σ ≈ 19 N about 50 N,
even box on box). With frictionless contacts (condim 1) the same slide holds 50 N to
σ ≈ 0.03 N, so the tangential force is applied here as regularised Coulomb friction:

    f_t,i = -μ(p_i) · f_n,i · v_t,i / sqrt(|v_t,i|² + ε²)

at each contact i, using the normal forces of the last physics step of a control period and
the probe's slip velocity then; it is applied over the next control period. The arm is kinematic, so friction cannot destabilise it;
it shows up in the wrench, which is what the friction map (SPEC §5.7) reads.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from backend.core.arrays import F64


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
        collisions: Names of robot/tool geoms (other than the face) touching the environment
            (see ``PhysicsCell.robot_collisions``; empty when not asked for).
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


class ContactSolver:
    """Collects probe contacts after a control period and sets the friction for the next.

    One vectorised read of MuJoCo's contact arrays per control period: contact points and
    normals go into a preallocated buffer ``B = [p | n | 1]`` (K, 7) and one product
    ``(f·B)ᵀ B`` gives every sum needed (total force, centre of pressure, normal force
    vector, moment of the normal forces); friction and the tcp wrench are then a few
    3-vector operations and the :class:`ContactState` is only assembled when asked for.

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
        is_proxy = np.zeros(model.ngeom, dtype=bool)
        is_proxy[proxy_geom_ids] = True
        is_env = np.zeros(model.ngeom, dtype=bool)
        is_env[env_geom_ids] = True
        # Pair code of (geom1, geom2): 1 probe contact with the proxy as geom1 (the frame
        # normal points from the proxy into the part), 2 with the proxy as geom2, 3 any other
        # geom against the environment (a collision), 0 neither.
        code = np.zeros((model.ngeom, model.ngeom), dtype=np.int8)
        code[np.ix_(is_proxy, is_env)] = 1
        code[np.ix_(is_env, is_proxy)] = 2
        other = ~is_proxy & ~is_env
        code[np.ix_(other, is_env)] = 3
        code[np.ix_(is_env, other)] = 3
        self._code = code
        self._is_env = is_env
        self.proxy_geom_ids = np.asarray(proxy_geom_ids, dtype=np.int64)
        ids = np.sort(self.proxy_geom_ids)
        # Proxies are one contiguous id range (they are added together): a cheap test.
        self._proxy_range = (
            (int(ids[0]), int(ids[-1]))
            if np.array_equal(ids, np.arange(ids[0], ids[-1] + 1))
            else None
        )
        self.friction = friction
        self._mu_fn: Callable[[F64], F64] | None = friction if callable(friction) else None
        self._mu = 0.0 if callable(friction) else float(friction)
        self.slip_eps = float(slip_eps_m_s)
        self._root = int(model.body_rootid[probe_body_id])
        self._buf = np.ones((0, 7))
        self._dist = np.zeros(0)
        self.clear()

    def clear(self) -> None:
        """Forget the contacts (after a reset)."""
        self._set_empty()

    def _set_empty(self) -> None:
        self.collision_geoms: tuple[int, ...] = ()
        self._k = 0
        self.fn: F64 = np.zeros(0)
        self.normal_force_n = 0.0
        self._w_fric: F64 = np.zeros(0)
        self._vhat = (0.0, 0.0, 0.0)
        self.data.xfrc_applied[self.probe_body_id] = 0.0

    def _rows(self, k: int) -> F64:
        if len(self._buf) < k:
            self._buf = np.ones((max(k, 2 * len(self._buf), 64), 7))
            self._dist = np.zeros(len(self._buf))
        return self._buf[:k]

    @property
    def points(self) -> F64:
        """Contact points (K, 3) of the last step [m] (base frame)."""
        return self._buf[: self._k, :3].copy()

    @property
    def normals(self) -> F64:
        """Contact normals (K, 3), out of the part toward the probe."""
        return -self._buf[: self._k, 3:6]

    @property
    def dist(self) -> F64:
        """Signed contact distances (K,) [m] (< 0: penetration)."""
        return self._dist[: self._k].copy()

    def collect(self) -> None:
        """Read the probe's contacts and normal forces of the step just taken.

        Also sets the friction force (``xfrc_applied`` of the probe) for the next steps.
        """
        d = self.data
        n = d.ncon
        if n == 0:
            self._set_empty()
            return
        c = d.contact
        g = c.geom
        g1 = g[:, 0]
        pr = self._proxy_range
        if pr is not None and pr[0] <= g1.min() and g1.max() <= pr[1]:
            # The usual case: only the face touches, each proxy as geom1 (sphere < box/mesh).
            self.collision_geoms = ()
            B = self._rows(n)
            B[:, :3] = c.pos
            B[:, 3:6] = c.frame[:, :3]
            self._dist[:n] = c.dist
            addr = c.efc_address
            fn = d.efc_force[:n] if addr[0] == 0 and addr[-1] == n - 1 else d.efc_force[addr]
        else:
            code = self._code[g1, g[:, 1]]
            collisions = self._robot_side(g, code)
            idx = np.flatnonzero((code == 1) | (code == 2))
            if len(idx) == 0:
                self._set_empty()
                self.collision_geoms = collisions
                return
            self.collision_geoms = collisions
            n = len(idx)
            B = self._rows(n)
            B[:, :3] = c.pos[idx]
            # Into the part: the frame normal when the proxy is geom1, its opposite otherwise.
            B[:, 3:6] = c.frame[idx, :3] * np.where(code[idx] == 2, -1.0, 1.0)[:, None]
            self._dist[:n] = c.dist[idx]
            fn = d.efc_force[c.efc_address[idx]]
        self._k = n
        self.fn = fn = np.maximum(fn, 0.0)
        # M[6] = (Σf·p, Σf·m, Σf), M[3:6, :3] = Σ f m pᵀ, with m = -n the normal into the part.
        M = (B * fn[:, None]).T @ B
        self._M = M
        self.normal_force_n = total = float(M[6, 6])
        if total <= 0.0:
            self._w_fric = np.zeros(0)
            self._vhat = (0.0, 0.0, 0.0)
            d.xfrc_applied[self.probe_body_id] = 0.0
            return
        self._update_friction(M[6].tolist(), total)

    def _robot_side(self, g: NDArray[np.int32], code: NDArray[np.int8]) -> tuple[int, ...]:
        coll = code == 3
        if not coll.any():
            return ()
        gc = g[coll]
        robot_side = np.where(self._is_env[gc[:, 0]], gc[:, 1], gc[:, 0])
        return tuple(sorted(set(robot_side.tolist())))

    def robot_side(self, data: mujoco.MjData) -> tuple[int, ...]:
        """Robot geoms (sorted ids) in contact with the environment in ``data``'s contacts."""
        if data.ncon == 0:
            return ()
        g = data.contact.geom
        return self._robot_side(g, self._code[g[:, 0], g[:, 1]])

    def _update_friction(self, sums: list[float], total: float) -> None:
        """Friction of the contacts just collected at the probe's current slip.

        The slip is that of the centre of pressure, tangential to the mean normal (the face
        is rigid, so contacts differ only by the spin ω × r, which is neglected: no
        torsional friction). Held as one force/torque at the probe's centre of mass in
        ``xfrc_applied`` over the next control period; kept per contact for the wrench.

        Args:
            sums: (Σf·p (3), Σf·m (3), Σf) of the contacts just collected.
            total: Σf [N].
        """
        d = self.data
        fpx, fpy, fpz, nx, ny, nz, _ = sums
        s = 1.0 / math.sqrt(nx * nx + ny * ny + nz * nz)
        nx, ny, nz = nx * s, ny * s, nz * s
        cx, cy, cz = fpx / total, fpy / total, fpz / total
        # Velocity of the probe body at the centre of pressure (com-based velocity).
        wx, wy, wz, vx, vy, vz = d.cvel[self.probe_body_id].tolist()
        ox, oy, oz = d.subtree_com[self._root].tolist()
        rx, ry, rz = cx - ox, cy - oy, cz - oz
        vx += wy * rz - wz * ry
        vy += wz * rx - wx * rz
        vz += wx * ry - wy * rx
        vn = vx * nx + vy * ny + vz * nz
        tx, ty, tz = vx - vn * nx, vy - vn * ny, vz - vn * nz
        s = 1.0 / math.sqrt(tx * tx + ty * ty + tz * tz + self.slip_eps**2)
        hx, hy, hz = tx * s, ty * s, tz * s
        self._vhat = (hx, hy, hz)
        if self._mu_fn is None:
            mu = self._mu
            W = -mu * total  # Σ w_i, w_i = -μ f_i
            wpx, wpy, wpz = -mu * fpx, -mu * fpy, -mu * fpz  # Σ w_i p_i
            self._w_fric = self.fn * -mu
        else:
            pts = self._buf[: self._k, :3]
            w = -np.asarray(self._mu_fn(pts.copy()), dtype=np.float64) * self.fn
            self._w_fric = w
            W = float(w.sum())
            wpx, wpy, wpz = (w @ pts).tolist()
        self._W, self._wp = W, (wpx, wpy, wpz)
        # Torque about the body's centre of mass of the forces at the contacts.
        bx, by, bz = d.xipos[self.probe_body_id].tolist()
        ax, ay, az = wpx - W * bx, wpy - W * by, wpz - W * bz
        d.xfrc_applied[self.probe_body_id] = (
            W * hx,
            W * hy,
            W * hz,
            ay * hz - az * hy,
            az * hx - ax * hz,
            ax * hy - ay * hx,
        )

    @property
    def f_friction(self) -> F64:
        """Friction force (K, 3) at each contact [N] (base frame)."""
        f: F64 = self._w_fric[:, None] * np.asarray(self._vhat)
        return f

    def wrench_list(self, T_base_tcp: list[list[float]]) -> list[float]:
        """:meth:`wrench_tcp` as 6 floats, from the tcp pose as nested lists (4 × 4)."""
        if self.normal_force_n <= 0.0:
            return [0.0] * 6
        hx, hy, hz = self._vhat
        W = self._W
        wpx, wpy, wpz = self._wp
        M = self._M
        # Force on the probe: normal forces (-Σ f·m) plus friction.
        Fx, Fy, Fz = -M[6, 3] + W * hx, -M[6, 4] + W * hy, -M[6, 5] + W * hz
        # Σ p_i × (f_i n_i) from S = Σ f m pᵀ (n = -m): (S[1,2] - S[2,1], ...).
        (_, s01, s02), (s10, _, s12), (s20, s21, _) = M[3:6, :3].tolist()
        (r00, r01, r02, px), (r10, r11, r12, py), (r20, r21, r22, pz), _ = T_base_tcp
        tx = s12 - s21 + wpy * hz - wpz * hy - (py * Fz - pz * Fy)
        ty = s20 - s02 + wpz * hx - wpx * hz - (pz * Fx - px * Fz)
        tz = s01 - s10 + wpx * hy - wpy * hx - (px * Fy - py * Fx)
        return [
            r00 * Fx + r10 * Fy + r20 * Fz,
            r01 * Fx + r11 * Fy + r21 * Fz,
            r02 * Fx + r12 * Fy + r22 * Fz,
            r00 * tx + r10 * ty + r20 * tz,
            r01 * tx + r11 * ty + r21 * tz,
            r02 * tx + r12 * ty + r22 * tz,
        ]

    def wrench_tcp(self, T_base_tcp: F64) -> F64:
        """Wrench (6,) on the probe from the environment, about the tcp, in the tcp frame."""
        return np.array(self.wrench_list(T_base_tcp.tolist()))

    def state(
        self, T_base_tcp: F64, compression_m: float, collisions: tuple[str, ...] = ()
    ) -> ContactState:
        """Summary of the last step's contact (see :class:`ContactState`).

        Args:
            T_base_tcp: The tcp pose (4, 4) now.
            compression_m: Spring compression [m].
            collisions: Robot geoms touching the environment (names), passed through.
        """
        total = self.normal_force_n
        points, forces = self.points, self.fn.copy()
        if total <= 0.0:
            nan = np.full(3, np.nan)
            return ContactState(
                False, 0.0, 0.0, 0.0, nan, nan, points, forces, compression_m, np.nan, collisions
            )
        M = self._M
        cop = M[6, :3] / total
        n = -M[6, 3:6] / np.linalg.norm(M[6, 3:6])
        ff = abs(self._W) * float(np.linalg.norm(self._vhat))
        tcp_offset = float(np.dot(T_base_tcp[:3, 3] - cop, T_base_tcp[:3, 2]))
        return ContactState(
            True,
            total,
            ff,
            float(max(0.0, -self.dist.min())),
            cop,
            n,
            points,
            forces,
            compression_m,
            tcp_offset,
            collisions,
        )
