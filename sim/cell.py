"""A complete simulated cell for scanning: robot + F/T + lasers + UT probe, with faults.

:func:`build_cell` assembles, for a scene and station, everything the scan controller
(``backend.control``) needs behind the ``backend.hardware`` Protocols:

* ``physics="quasistatic"`` (default): :class:`QuasiStaticRobot`, a kinematic UR10e
  (position-controlled arm, joint speed/acceleration limits, DLS Cartesian velocity) whose
  sprung probe is a quasi-static spring against the true part mesh, found by ray casting
  a grid of points of the 25 × 25 mm face along tool z. Cheap enough for ≥10× real time.
* ``physics="mujoco"``: ``sim.physics.SimRobot`` (MuJoCo contact dynamics).

Contact model of the quasi-static probe (SI): the face at rest stands ``rest_offset`` beyond
the tcp along tool z; with ``s`` the nearest surface distance beyond the tcp plane
(over the face grid) the spring compression is ``c = rest_offset − s`` and the axial force
``k·c + b·ċ`` (a hard stop beyond ``travel``). The part pushes back along its outward
normal; Coulomb friction ``μ·F_n`` opposes the tangential tcp velocity (regularised below
1 mm/s). The F/T reads that wrench about the tcp in the tcp frame (pressing: Fz < 0) plus
white noise. The couplant film under the UT beam (what the front-wall gate measures) is
``film0 + c_F·(F_ref − F_n) + ½·w·|tan θ|`` — it thins with force and opens with the tilt θ
of the face against the surface (w the face width).

Fault injection (:class:`Faults`): blocked lasers (never return) and a force spike added
to the measured wrench over a time window.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray

from backend.core.transforms import invert_T, make_T, rotate_vectors, transform_points
from backend.hardware import AScan, LaserReading, RobotState
from backend.robot import UR10E, RobotModel, ToolCalibration, ik_tcp, load_tool_calibration
from backend.robot import nearest_solution as _nearest

from .errors import SimError
from .lasers import SimLaserArray
from .ndt import SimUltrasonicProbe, UtProbeConfig
from .scene import Scene, load_scene
from .world import World, build_world

F64 = NDArray[np.float64]
Q_REF = np.array([0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0])
"""An elbow-up, wrist-down reference configuration [rad]."""


@dataclass(frozen=True)
class Faults:
    """Injected faults.

    Attributes:
        blocked_lasers: Indices of lasers that never return a distance.
        force_spike: ``(t_start_s, duration_s, extra_force_n)``: the measured pressing
            force is raised by ``extra_force_n`` over that window of controller time.
    """

    blocked_lasers: tuple[int, ...] = ()
    force_spike: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class ContactTruth:
    """Ground truth of the probe contact after the last control period (base frame).

    Attributes:
        in_contact: The face touches the part.
        normal_force_n: Normal force [N].
        point_base: Contact point (3,) [m]; NaN when not in contact.
        normal_base: Outward surface normal (3,) there; NaN when not in contact.
        compression_m: Spring compression [m] (≤ 0: free).
        film_m: Couplant film under the beam [m].
    """

    in_contact: bool
    normal_force_n: float
    point_base: F64
    normal_base: F64
    compression_m: float
    film_m: float


@dataclass(frozen=True)
class CouplantModel:
    """Couplant film under the CW probe (see the module docstring).

    Attributes:
        film_m: Film at the reference force and no tilt [m].
        per_newton_m: Thinning per newton above the reference force [m/N].
        reference_force_n: Reference force [N].
    """

    film_m: float = 0.4e-3
    per_newton_m: float = 4e-6
    reference_force_n: float = 50.0


class QuasiStaticRobot:
    """Kinematic UR10e with a quasi-static sprung probe (implements ``backend.hardware.Robot``).

    Args:
        world: The built scene (ray caster, part).
        station: Station index (its base frame is the robot base).
        tool: Tool calibration.
        q0: Initial joint positions (6,) [rad].
        seed: F/T noise seed.
        control_period_s: Control period [s].
        friction: Coulomb μ, or a function of base-frame points (N, 3) → (N,) μ.
        ft_noise: (σ_force [N], σ_torque [N·m]).
        couplant: Couplant film model.
        face_grid: Face sample points per side.
        dls_damping: Damping of the Cartesian velocity solve.
    """

    def __init__(
        self,
        world: World,
        station: int,
        tool: ToolCalibration,
        *,
        q0: ArrayLike,
        seed: int = 0,
        control_period_s: float = 0.002,
        friction: float | Callable[[F64], F64] = 0.25,
        ft_noise: tuple[float, float] = (0.05, 0.002),
        couplant: CouplantModel | None = None,
        face_grid: int = 3,
        dls_damping: float = 0.01,
    ) -> None:
        self.world = world
        self.station = station
        self.tool = tool
        self.model = RobotModel(tool)
        self.robot = UR10E
        self.T_cell_base = world.T_cell_base[station]
        self.T_base_cell = invert_T(self.T_cell_base)
        self.friction = friction
        self.couplant = couplant or CouplantModel()
        self.dls_damping = dls_damping
        self._period = float(control_period_s)
        self._rng = np.random.default_rng(seed)
        self._sigma = np.array([ft_noise[0]] * 3 + [ft_noise[1]] * 3)
        half = 0.5 * np.asarray(tool.probe_face_size, dtype=np.float64)
        a = np.linspace(-half[0], half[0], face_grid)
        b = np.linspace(-half[1], half[1], face_grid)
        A, B = np.meshgrid(a, b)
        self._face_tcp = np.column_stack([A.ravel(), B.ravel(), np.zeros(A.size)])
        self._face_width = float(min(tool.probe_face_size))
        self._lookback = 0.03
        self._T_tcp_flange = invert_T(tool.T_flange_tcp)
        self._T_tcp_laser = self._T_tcp_flange[None] @ np.asarray(tool.T_flange_laser, float)
        self._q = np.zeros(6)
        self._qd = np.zeros(6)
        self._cycle = 0
        self._mode = "hold"
        self._target = np.zeros(6)
        self._compression = -1.0
        self.reset(q0)

    # --- Robot protocol ---------------------------------------------------------------
    @property
    def control_period_s(self) -> float:
        """Control period [s]."""
        return self._period

    def state(self) -> RobotState:
        """State after the last :meth:`sync`."""
        return self._state

    def command_joint_positions(self, q: NDArray[np.float64]) -> None:
        """Servo toward joint positions (6,) [rad]."""
        self._mode, self._target = "position", self._vec(q, "q")

    def command_joint_velocities(self, qd: NDArray[np.float64]) -> None:
        """Joint speeds (6,) [rad/s]."""
        self._mode, self._target = "velocity", self._vec(qd, "qd")

    def command_tcp_velocity(self, twist_base: NDArray[np.float64]) -> None:
        """TCP twist (6,) in the base frame [m/s, rad/s]."""
        self._mode, self._target = "tcp_velocity", self._vec(twist_base, "twist_base")

    def stop(self) -> None:
        """Decelerate to rest at the acceleration limit."""
        self._mode, self._target = "stop", np.zeros(6)

    def sync(self) -> RobotState:
        """Advance one control period and return the new state."""
        T = self._period
        qd = self._limit(self._desired_velocity())
        q1 = np.clip(self._q + qd * T, self.robot.q_min, self.robot.q_max)
        self._qd = (q1 - self._q) / T
        self._q = q1
        self._cycle += 1
        self._update_contact()
        self._state = self._make_state()
        return self._state

    # --- extras -----------------------------------------------------------------------
    def reset(self, q: ArrayLike) -> None:
        """Put the arm at rest at ``q`` (6,), time zero, holding position."""
        self._q = self._vec(q, "q")
        self._qd = np.zeros(6)
        self._mode = "hold"
        self._target = self._q.copy()
        self._cycle = 0
        self._compression = -1.0
        self._update_contact()
        self._state = self._make_state()

    def reset_to(self, q: ArrayLike) -> None:
        """Alias of :meth:`reset` (the name ``SimCell.reset_robot`` uses)."""
        self.reset(q)

    def pose_fn(self, frame: Literal["tcp", "flange"] = "tcp") -> Callable[[], F64]:
        """Callable returning the current pose (4, 4) of ``frame`` in the base frame."""
        if frame == "tcp":
            return lambda: self._T_tcp.copy()
        if frame == "flange":
            return lambda: self._T_tcp @ self._T_tcp_flange
        raise SimError(f"frame must be 'tcp' or 'flange', got {frame!r}")

    @property
    def contact(self) -> ContactTruth:
        """Ground-truth contact after the last period."""
        return self._truth

    # --- internals --------------------------------------------------------------------

    @staticmethod
    def _vec(v: ArrayLike, name: str) -> F64:
        a = np.asarray(v, dtype=np.float64)
        if a.shape != (6,) or not np.all(np.isfinite(a)):
            raise SimError(f"{name} must be 6 finite numbers, got shape {a.shape}")
        return a.copy()

    def _desired_velocity(self) -> F64:
        if self._mode in ("hold", "stop"):
            return np.zeros(6)
        if self._mode == "velocity":
            return self._target
        if self._mode == "tcp_velocity":
            J = self._J
            A = J @ J.T + self.dls_damping**2 * np.eye(6)
            return np.asarray(J.T @ np.linalg.solve(A, self._target), dtype=np.float64)
        e = self._target - self._q
        v = np.sign(e) * np.minimum(
            np.abs(e) / self._period, np.sqrt(2.0 * self.robot.a_max * np.abs(e))
        )
        return np.asarray(v, dtype=np.float64)

    def _limit(self, qd: F64) -> F64:
        vmax, amax = self.robot.v_max, self.robot.a_max
        s_v = float(np.min(vmax / np.maximum(np.abs(qd), 1e-300)))
        if s_v < 1.0:
            qd = qd * s_v
        dq = qd - self._qd
        s_a = float(np.min(amax * self._period / np.maximum(np.abs(dq), 1e-300)))
        if s_a < 1.0:
            qd = self._qd + dq * s_a
        return qd

    def _update_contact(self) -> None:
        """Pose, Jacobian, probe contact and laser hits of the new configuration.

        The face rays and the laser beams go to the ray caster in one call.
        """
        self._T_tcp = self.model.frame_pose(self._q, "tcp")
        self._J = self.model.jacobian(self._q, "tcp")
        R, p = self._T_tcp[:3, :3], self._T_tcp[:3, 3]
        z = R[:, 2]
        origins_base = self._face_tcp @ R.T + (p - self._lookback * z)
        T_bl = self._T_tcp @ self._T_tcp_laser
        nf = len(origins_base)
        o = np.concatenate([origins_base, T_bl[:, :3, 3]])
        d = np.concatenate([np.broadcast_to(z, (nf, 3)), T_bl[:, :3, 2]])
        Rc, tc = self.T_cell_base[:3, :3], self.T_cell_base[:3, 3]
        hits = self.world.cast(o @ Rc.T + tc, d @ Rc.T)
        self._laser_hits = (hits.t[nf:], hits.geometry[nf:])
        t_face = hits.t[:nf]
        s = np.where(
            (hits.geometry[:nf] == 0) & np.isfinite(t_face), t_face - self._lookback, np.inf
        )
        i = int(np.argmin(s))
        rest = self.tool.probe_rest_offset
        c = rest - float(s[i]) if np.isfinite(s[i]) else -1.0
        c_prev = self._compression
        self._compression = c
        nan3 = np.full(3, np.nan)
        c_ = self.couplant
        if c <= 0.0:
            self._wrench = np.zeros(6)
            self._truth = ContactTruth(False, 0.0, nan3, nan3, c, c_.film_m - c)
            return
        k, travel = self.tool.probe_stiffness, self.tool.probe_travel
        axial = k * min(c, travel) + 1e6 * max(c - travel, 0.0)
        if c_prev > 0.0:
            axial += self.tool.probe_damping * (c - c_prev) / self._period
        n = self.T_base_cell[:3, :3] @ hits.normal_cell[i]
        if n @ z > 0.0:
            n = -n
        cos_t = max(float(-(n @ z)), 0.5)
        fn = max(axial, 0.0) / cos_t
        point = origins_base[i] + (self._lookback + s[i]) * z
        v = self._J[:3] @ self._qd
        vt = v - (v @ n) * n
        mu = (
            float(np.asarray(self.friction(point[None]))[0])
            if callable(self.friction)
            else float(self.friction)
        )
        F = fn * n - (mu * fn / np.sqrt(vt @ vt + 1e-6)) * vt
        r = point - p
        tau = np.array(
            [r[1] * F[2] - r[2] * F[1], r[2] * F[0] - r[0] * F[2], r[0] * F[1] - r[1] * F[0]]
        )
        self._wrench = np.concatenate([R.T @ F, R.T @ tau])
        tilt = float(np.sqrt(max(1.0 - cos_t**2, 0.0)) / cos_t)
        film = (
            c_.film_m
            + c_.per_newton_m * (c_.reference_force_n - fn)
            + 0.5 * self._face_width * tilt
        )
        self._truth = ContactTruth(True, fn, point, n, c, max(film, 2e-5))

    def laser_reading(self, rng: np.random.Generator) -> LaserReading:
        """The lasers at the current pose (the HG-C1030 model of :mod:`sim.lasers`)."""
        t, _g = self._laser_hits
        tool = self.tool
        ok = np.isfinite(t) & (np.abs(t - tool.laser_range) <= tool.laser_range_tolerance)
        dist = np.where(ok, t + rng.normal(0.0, tool.laser_accuracy, len(t)), np.nan)
        pts = np.full((len(t), 3), np.nan)
        T = self._T_tcp_laser[ok]
        pts[ok] = T[:, :3, 3] + T[:, :3, 2] * dist[ok, None]
        return LaserReading(distances_m=dist, points_tcp=pts)

    def _make_state(self) -> RobotState:
        w = self._wrench + self._rng.normal(0.0, 1.0, 6) * self._sigma
        return RobotState(
            t_s=self._cycle * self._period,
            q=self._q.copy(),
            qd=self._qd.copy(),
            T_base_tcp=self._T_tcp.copy(),
            wrench_tcp=w,
        )


class CellLaserArray:
    """The lasers of a :class:`QuasiStaticRobot`, read from its last ray cast (a LaserArray)."""

    def __init__(self, robot: QuasiStaticRobot, rng: np.random.Generator) -> None:
        self.robot = robot
        self.rng = rng

    def read(self) -> LaserReading:
        return self.robot.laser_reading(self.rng)


class FaultyRobot:
    """A Robot whose measured wrench carries an injected force spike.

    Args:
        inner: The robot to wrap.
        spike: ``(t_start_s, duration_s, extra_force_n)``.
    """

    def __init__(self, inner: Any, spike: tuple[float, float, float]) -> None:
        self.inner = inner
        self.spike = spike

    @property
    def control_period_s(self) -> float:
        return float(self.inner.control_period_s)

    def _patch(self, s: RobotState) -> RobotState:
        t0, dur, extra = self.spike
        if not t0 <= s.t_s < t0 + dur:
            return s
        w = s.wrench_tcp.copy()
        w[2] -= extra
        return RobotState(s.t_s, s.q, s.qd, s.T_base_tcp, w)

    def state(self) -> RobotState:
        return self._patch(self.inner.state())

    def command_joint_positions(self, q: NDArray[np.float64]) -> None:
        self.inner.command_joint_positions(q)

    def command_joint_velocities(self, qd: NDArray[np.float64]) -> None:
        self.inner.command_joint_velocities(qd)

    def command_tcp_velocity(self, twist_base: NDArray[np.float64]) -> None:
        self.inner.command_tcp_velocity(twist_base)

    def stop(self) -> None:
        self.inner.stop()

    def sync(self) -> RobotState:
        return self._patch(self.inner.sync())


class BlockedLasers:
    """A LaserArray with some beams blocked (they return NaN)."""

    def __init__(self, inner: Any, blocked: tuple[int, ...]) -> None:
        self.inner = inner
        self.blocked = np.asarray(blocked, dtype=np.int64)

    def read(self) -> LaserReading:
        r = self.inner.read()
        d = r.distances_m.copy()
        p = r.points_tcp.copy()
        d[self.blocked] = np.nan
        p[self.blocked] = np.nan
        return LaserReading(distances_m=d, points_tcp=p)


@dataclass
class SimCell:
    """Everything a scan needs in one simulated station.

    Attributes:
        scene: The scene.
        world: Its built world.
        station: Station index.
        tool: Tool calibration.
        robot: The Robot (possibly wrapped with faults).
        lasers: The LaserArray (possibly with blocked beams).
        probe: The UT probe.
        contact: Callable returning the ground-truth :class:`ContactTruth`.
        mesh_base: True part surface in the base frame.
    """

    scene: Scene
    world: World
    station: int
    tool: ToolCalibration
    robot: Any
    lasers: Any
    probe: SimUltrasonicProbe
    contact: Callable[[], ContactTruth]
    mesh_base: trimesh.Trimesh
    extras: dict[str, Any] = field(default_factory=dict)

    def reset_robot(self, q: ArrayLike) -> None:
        """Put the (unwrapped) robot at rest at ``q`` (6,) [rad], time zero."""
        inner = self.robot.inner if isinstance(self.robot, FaultyRobot) else self.robot
        inner.reset(np.asarray(q, dtype=np.float64))

    @property
    def T_base_part(self) -> F64:
        """Part pose (4, 4) in the base frame."""
        return np.asarray(self.world.T_base_cell(self.station) @ self.world.T_cell_part)

    def to_part(self, points_base: ArrayLike) -> F64:
        """Points (N, 3) from the base frame to the part frame."""
        return transform_points(invert_T(self.T_base_part), np.asarray(points_base, float))

    def true_normals_base(self, points_base: ArrayLike) -> F64:
        """Analytic outward normals (N, 3) of the part at points (N, 3) near its surface."""
        part = self.world.part
        uv = part.uv_of(self.to_part(points_base))
        return rotate_vectors(self.T_base_part, part.normals(uv))

    def surface_distance(self, points_base: ArrayLike) -> F64:
        """Unsigned distance (N,) [m] of points (N, 3) to the true surface mesh."""
        _, d, _ = trimesh.proximity.closest_point(
            self.mesh_base, np.asarray(points_base, dtype=np.float64).reshape(-1, 3)
        )
        return np.asarray(d, dtype=np.float64)


def build_cell(
    scene: Scene | str,
    station: int | str = 0,
    *,
    physics: Literal["quasistatic", "mujoco"] = "quasistatic",
    q0: ArrayLike | None = None,
    seed: int = 0,
    friction: float | Callable[[F64], F64] = 0.25,
    faults: Faults | None = None,
    ut: UtProbeConfig | None = None,
    couplant: CouplantModel | None = None,
) -> SimCell:
    """Assemble a simulated scanning cell for a scene and station.

    Args:
        scene: A scene, a built-in scene name or a scene file path.
        station: Station index or name.
        physics: Contact model (see the module docstring).
        q0: Initial joint positions (6,) [rad]; default :data:`Q_REF`.
        seed: Seed of every noise source.
        friction: Coulomb μ or a friction map of base-frame points.
        faults: Injected faults.
        ut: UT probe settings.
        couplant: Couplant film model.
    """
    sc = scene if isinstance(scene, Scene) else load_scene(str(scene))
    world = build_world(sc)
    k = sc.station_index(station)
    tool = load_tool_calibration("cw_probe")
    q_init = Q_REF.copy() if q0 is None else np.asarray(q0, dtype=np.float64)
    rng = np.random.default_rng(seed)
    cm = couplant or CouplantModel()
    robot: Any
    if physics == "quasistatic":
        qs = QuasiStaticRobot(world, k, tool, q0=q_init, seed=seed, friction=friction, couplant=cm)
        robot, tcp = qs, qs.pose_fn("tcp")
        lasers: Any = CellLaserArray(qs, rng)

        def contact() -> ContactTruth:
            return qs.contact

    elif physics == "mujoco":
        from .physics import ContactParams, SimRobot, build_physics

        pc = build_physics(sc, k, params=ContactParams(friction=friction))
        mj = SimRobot(pc, q0=q_init, seed=seed)
        robot, tcp = mj, mj.pose_fn("tcp")
        lasers = SimLaserArray(world, k, tool, mj.pose_fn("flange"), rng)

        def contact() -> ContactTruth:
            cs = pc.contact_state()
            fn = cs.normal_force_n
            film = cm.film_m + cm.per_newton_m * (cm.reference_force_n - fn)
            return ContactTruth(
                cs.in_contact,
                fn,
                cs.point_base,
                cs.normal_base,
                cs.probe_compression_m,
                max(film, 2e-5) if cs.in_contact else cm.film_m + 0.005,
            )

    else:
        raise SimError(f"physics must be 'quasistatic' or 'mujoco', got {physics!r}")

    part = world.part
    T_part_base = invert_T(world.T_base_cell(k) @ world.T_cell_part)

    def query(points_base: F64) -> tuple[Any, F64]:
        structure = part.structure_at(transform_points(T_part_base, points_base))
        return structure, np.full(len(points_base), contact().film_m)

    probe = SimUltrasonicProbe(tcp, query, rng=np.random.default_rng(seed + 1), config=ut)
    f = faults or Faults()
    if f.blocked_lasers:
        lasers = BlockedLasers(lasers, f.blocked_lasers)
    if f.force_spike is not None:
        robot = FaultyRobot(robot, f.force_spike)
    return SimCell(sc, world, k, tool, robot, lasers, probe, contact, world.part_mesh_in_base(k))


def reference_configuration(p_base: ArrayLike) -> F64:
    """:data:`Q_REF` turned about joint 1 to face a base-frame point (3,) (branch choice)."""
    p = np.asarray(p_base, dtype=np.float64)
    q = Q_REF.copy()
    # At Q_REF the tcp lies at azimuth ≈ atan2(-0.174, -0.691) in the base frame.
    q[0] += np.arctan2(p[1], p[0]) - np.arctan2(-0.174, -0.691)
    q[0] = (q[0] + np.pi) % (2 * np.pi) - np.pi
    return q


def fire_batch(probe: SimUltrasonicProbe, poses: F64) -> list[AScan]:
    """A-scans at several poses without moving (for tests of the gates)."""
    samples = probe.fire_at(poses)
    c = probe.config
    return [
        AScan(s, c.sample_rate_hz, c.frequency_hz, T) for s, T in zip(samples, poses, strict=True)
    ]


def truth_raster_plan(
    cell: SimCell,
    *,
    center_part: ArrayLike,
    size_m: tuple[float, float],
    spacing_m: float = 0.02,
    step_m: float = 0.005,
    standoff_m: float = 0.02,
    up_part: ArrayLike | None = None,
) -> dict[str, Any]:
    """A raster of tool poses on the *true* surface (a ground-truth test/demo fixture).

    Lines run along the tangent frame's x at ``center_part``, ``spacing_m`` apart along y,
    snake ordered, waypoints every ``step_m``. The result follows docs/scan-format.md's
    plan subset: ``waypoints`` (p, n, segment), ``tool_poses``, ``joint_path`` and
    ``approach.joint_path`` (from :data:`Q_REF`-nearest configurations).

    Args:
        cell: The cell.
        center_part: ROI centre (3,) in the part frame (near the surface).
        size_m: ROI extent (along x, along y) of the tangent frame [m].
        spacing_m: Line spacing [m].
        step_m: Waypoint step [m].
        standoff_m: Approach standoff above the first waypoint [m].
        up_part: Optional up hint (3,) for the tangent frame (its y).
    """
    part = cell.world.part
    at = [float(v) for v in np.asarray(center_part, dtype=np.float64).reshape(3)]
    up = None if up_part is None else [float(v) for v in np.asarray(up_part, float).reshape(3)]
    T_pf = part.frame_at(at, up=up)
    nx = round(size_m[0] / step_m) + 1
    ny = round(size_m[1] / spacing_m) + 1
    xs = np.linspace(-size_m[0] / 2, size_m[0] / 2, nx)
    ys = np.linspace(-size_m[1] / 2, size_m[1] / 2, ny)
    T_bp = cell.T_base_part
    pts, nrm, seg, travel = [], [], [], []
    for j, y in enumerate(ys):
        x = xs if j % 2 == 0 else xs[::-1]
        ab = np.column_stack([x, np.full(nx, y)])
        p_part = part.lift(T_pf, ab)
        n_part = part.normals(part.uv_of(p_part))
        pts.append(transform_points(T_bp, p_part))
        nrm.append(rotate_vectors(T_bp, n_part))
        seg.append(np.full(nx, j))
        d = rotate_vectors(T_bp, T_pf[:3, 0][None])[0] * (1.0 if j % 2 == 0 else -1.0)
        travel.append(np.tile(d, (nx, 1)))
    P, N, S, D = (np.concatenate(a) for a in (pts, nrm, seg, travel))
    z = -N
    x = D - (D * z).sum(axis=1, keepdims=True) * z
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=2)
    T = np.tile(np.eye(4), (len(P), 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = P
    q_path = []
    q_prev = reference_configuration(P[0])
    for Ti in T:
        q = _nearest(ik_tcp(Ti, cell.tool).q[0], q_prev)
        if not np.all(np.isfinite(q)):
            raise SimError(f"raster pose at {Ti[:3, 3].round(3).tolist()} is unreachable")
        q_path.append(q)
        q_prev = q
    T_stand = T[0].copy()
    T_stand[:3, 3] -= standoff_m * T[0][:3, 2]
    q_stand = _nearest(ik_tcp(T_stand, cell.tool).q[0], q_path[0])
    T_home = T[0].copy()
    T_home[:3, 3] -= 0.2 * T[0][:3, 2]
    q_home = _nearest(ik_tcp(T_home, cell.tool).q[0], q_path[0])
    return {
        "format": "hullscan.plan/1",
        "source": "truth_raster_plan (ground-truth fixture)",
        "frame": "base",
        "waypoints": [
            {"p": p.tolist(), "n": n.tolist(), "segment": int(s)}
            for p, n, s in zip(P, N, S, strict=True)
        ],
        "tool_poses": T.tolist(),
        "joint_path": np.asarray(q_path).tolist(),
        "approach": {"joint_path": [q_home.tolist(), q_stand.tolist()]},
        "roi": {
            "T_part_frame": T_pf.tolist(),
            "size_m": [float(size_m[0]), float(size_m[1])],
        },
    }


__all__ = [
    "Q_REF",
    "BlockedLasers",
    "ContactTruth",
    "CouplantModel",
    "Faults",
    "FaultyRobot",
    "QuasiStaticRobot",
    "SimCell",
    "build_cell",
    "fire_batch",
    "make_T",
    "reference_configuration",
    "truth_raster_plan",
]
