"""A complete simulated scanning cell: MuJoCo robot + F/T + lasers + UT probe, with faults.

:func:`build_cell` assembles, for a scene and station, everything the scan controller
(``backend.control``) needs behind the ``backend.hardware`` Protocols, on the MuJoCo
physics cell of :mod:`sim.physics` (probe–part contact is MuJoCo contact):

* ``robot``: :class:`sim.physics.SimRobot` (500 Hz, kinematic position-controlled arm,
  dynamic sprung probe and contact); its ``wrench_tcp`` is the F/T reading
  (:class:`sim.physics.SimForceTorqueSensor`, the part on the tool, pressing → Fz < 0).
* ``lasers``: :class:`TcpLaserArray`, the HG-C1030 model of :mod:`sim.lasers` on the
  robot's live tcp pose (``SimRobot.pose_fn("tcp")``), ray cast against the true part.
* ``probe``: :class:`TriggeredUtProbe`, the CW probe on the live tcp pose
  (``SimRobot.pose_fn("tcp")``) with a couplant film computed from the *actual* probe
  pose, contact force and the true surface (:class:`CouplantModel`); it implements
  ``backend.hardware.UltrasonicProbe`` (``fire``) and the buffered, position-triggered
  acquisition ``trigger``/``collect`` of ``backend.control.TriggeredProbe``.

Couplant film under the UT beam (what the front-wall gate measures as the probe offset):
the probe face is a rigid 25 × 25 mm plane at the tcp orientation; rays along tool z from
a grid over the face and from each beam ray footprint point find the gap ``g(x)`` between
the face plane and the true mesh. The face rests on its lowest points, so the film at a
beam point is ``g(x) − min_face g`` (this carries the real tilt of the face against the
true surface, ≈ ½·w·tan θ at the centre, and the surface curvature under the face), plus
the gel layer squeezed by the contact force ``h₀ + c_F·(F_ref − F_n)``, plus the surface
roughness ``r(x)`` (a seeded, stationary random field, RMS ``roughness_rms_m``).

Fault injection (:class:`Faults`): blocked lasers (never return) and a force spike added
to the measured wrench over a time window.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray

from backend.core.transforms import invert_T, make_T, rotate_vectors, transform_points
from backend.hardware import AScan, LaserReading, RobotState
from backend.robot import ToolCalibration, ik_tcp, load_tool_calibration
from backend.robot import nearest_solution as _nearest

from .errors import SimError
from .ndt import SimUltrasonicProbe, UtProbeConfig
from .scene import Scene, load_scene
from .world import World, build_world

F64 = NDArray[np.float64]
Q_REF = np.array([0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0])
"""An elbow-up, wrist-down reference configuration [rad]."""
CELL_UT = UtProbeConfig(duration_s=38e-6)
"""The cell's UT settings: the default probe with a 38 µs record (front wall at ~14 µs, the
gates end by ~26 µs). 38 µs keeps the synthesis FFT at 4096 points; 40 µs needs 8192 and
makes each A-scan about 5× slower."""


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
        point_base: Centre of pressure (3,) [m]; NaN when not in contact.
        normal_base: Outward surface normal (3,) there; NaN when not in contact.
        compression_m: Spring compression [m] (≤ 0: free).
    """

    in_contact: bool
    normal_force_n: float
    point_base: F64
    normal_base: F64
    compression_m: float


@dataclass(frozen=True)
class CouplantModel:
    """Couplant film under the CW probe (see the module docstring), SI.

    Attributes:
        gel_film_m: Gel layer under the face at the reference force [m].
        per_newton_m: Thinning of the gel layer per newton above the reference [m/N].
        min_gel_m: Thinnest gel layer [m].
        reference_force_n: Reference force [N].
        roughness_rms_m: RMS height of the surface roughness field [m].
        roughness_wavelengths_m: (shortest, longest) wavelength of the roughness [m].
        roughness_waves: Plane waves summed into the roughness field.
        face_grid: Gap samples per side of the face (edges included).
        lookback_m: Rays start this far behind the tcp plane [m].
        seed: Seed of the roughness field.
    """

    gel_film_m: float = 0.10e-3
    per_newton_m: float = 2e-6
    min_gel_m: float = 0.02e-3
    reference_force_n: float = 50.0
    roughness_rms_m: float = 20e-6
    roughness_wavelengths_m: tuple[float, float] = (0.002, 0.02)
    roughness_waves: int = 32
    face_grid: int = 7
    lookback_m: float = 0.03
    seed: int = 0


class CouplantFilm:
    """The couplant film under beam points for a probe pose (see the module docstring).

    Args:
        world: The built scene (ray caster).
        station: Station index (base frame).
        tool: Tool calibration (face size).
        model: Film parameters.
    """

    def __init__(self, world: World, station: int, tool: ToolCalibration, model: CouplantModel):
        self.world = world
        self.model = model
        self.T_cell_base = world.T_cell_base[station]
        half = 0.5 * np.asarray(tool.probe_face_size, dtype=np.float64)
        g = model.face_grid
        A, B = np.meshgrid(np.linspace(-half[0], half[0], g), np.linspace(-half[1], half[1], g))
        self.face_tcp = np.column_stack([A.ravel(), B.ravel(), np.zeros(A.size)])
        rng = np.random.default_rng(model.seed)
        n = model.roughness_waves
        lo, hi = model.roughness_wavelengths_m
        lam = np.exp(rng.uniform(np.log(lo), np.log(hi), n))
        d = rng.normal(size=(n, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        self._k = d * (2.0 * np.pi / lam)[:, None]
        self._phase = rng.uniform(0.0, 2.0 * np.pi, n)
        # Equal power per wave: RMS of Σ a·sin = a·√(n/2).
        self._amp = model.roughness_rms_m / np.sqrt(n / 2.0)

    def roughness_m(self, points_base: F64) -> F64:
        """Roughness height (N,) [m] of the surface at points (N, 3) (zero mean)."""
        p = np.asarray(points_base, dtype=np.float64).reshape(-1, 3)
        return np.asarray(self._amp * np.sin(p @ self._k.T + self._phase).sum(axis=1))

    def gaps_m(self, T_base_tcp: F64, points_tcp: F64) -> F64:
        """Gap (N,) [m] along tool z from the tcp plane to the true part at tcp-frame
        points (N, 3) (z ignored); inf where the ray misses the part."""
        R, p = T_base_tcp[:3, :3], T_base_tcp[:3, 3]
        z = R[:, 2]
        lb = self.model.lookback_m
        o = points_tcp[:, :2] @ R[:, :2].T + (p - lb * z)
        Rc, tc = self.T_cell_base[:3, :3], self.T_cell_base[:3, 3]
        d = np.broadcast_to(z @ Rc.T, o.shape)
        hits = self.world.cast(o @ Rc.T + tc, np.ascontiguousarray(d))
        return np.where((hits.geometry == 0) & np.isfinite(hits.t), hits.t - lb, np.inf)

    def film_m(
        self, T_base_tcp: F64, beam_points_base: F64, force_n: float, in_contact: bool
    ) -> F64:
        """Film thickness (K,) [m] under beam points (K, 3) for a tcp pose (4, 4).

        Args:
            T_base_tcp: Probe pose.
            beam_points_base: Beam footprint points in the tcp plane (base frame).
            force_n: Contact normal force [N].
            in_contact: The face touches the part (else an air gap: no coupling).
        """
        m = self.model
        T_tcp_base = invert_T(T_base_tcp)
        beam_tcp = transform_points(T_tcp_base, beam_points_base)
        g = self.gaps_m(T_base_tcp, np.concatenate([self.face_tcp, beam_tcp]))
        nf = len(self.face_tcp)
        g_face, g_beam = g[:nf], g[nf:]
        seat = float(np.min(g_face)) if np.isfinite(g_face).any() else 0.0
        gel = max(m.gel_film_m + m.per_newton_m * (m.reference_force_n - force_n), m.min_gel_m)
        film = g_beam - seat + gel + self.roughness_m(beam_points_base)
        if not in_contact:
            film = film + 0.005
        film = np.where(np.isfinite(film), film, 0.005)
        return np.asarray(np.maximum(film, 5e-6), dtype=np.float64)


class TriggeredUtProbe:
    """The simulated CW probe with buffered, position-triggered acquisition.

    ``trigger()`` latches what the shot sees *now* (tcp pose, film from the live contact);
    ``collect()`` synthesises every latched shot in batches (like a digitiser's
    acquisition buffer read after the line). ``fire()`` is the single synchronous shot of
    ``backend.hardware.UltrasonicProbe``.

    Args:
        pose: Returns the live T_base_tcp (4, 4).
        structure: Maps part-frame-independent base points (K, 3) to a LocalStructure.
        film: Couplant film computer.
        contact: Returns the live :class:`ContactTruth`.
        rng: Noise source of the A-scans.
        config: Probe settings.
        batch: Shots synthesised per batch.
    """

    def __init__(
        self,
        pose: Callable[[], F64],
        structure: Callable[[F64], Any],
        film: CouplantFilm,
        contact: Callable[[], ContactTruth],
        *,
        rng: np.random.Generator,
        config: UtProbeConfig | None = None,
        batch: int = 256,
    ) -> None:
        self._pose = pose
        self._structure = structure
        self._filmc = film
        self._contact = contact
        self._pending_film: F64 = np.zeros(0)
        self.sim = SimUltrasonicProbe(pose, self._query, rng=rng, config=config)
        self.config = self.sim.config
        self.batch = int(batch)
        self._poses: list[F64] = []
        self._films: list[F64] = []

    def _query(self, points_base: F64) -> tuple[Any, F64]:
        return self._structure(points_base), self._pending_film

    def _latch(self) -> tuple[F64, F64]:
        T = np.array(self._pose(), dtype=np.float64)
        c = self._contact()
        pts = self.sim.beam_points_base(T)
        return T, self._filmc.film_m(T, pts, c.normal_force_n, c.in_contact)

    def _synthesise(self, poses: F64, films: F64) -> F64:
        self._pending_film = films.reshape(-1)
        try:
            return self.sim.fire_at(poses)
        finally:
            self._pending_film = np.zeros(0)

    def _ascans(self, poses: F64, samples: F64) -> list[AScan]:
        c = self.config
        return [
            AScan(s, c.sample_rate_hz, c.frequency_hz, T)
            for s, T in zip(samples, poses, strict=True)
        ]

    def fire(self) -> AScan:
        """Fire once at the current pose (synchronous)."""
        T, film = self._latch()
        return self._ascans(T[None], self._synthesise(T[None], film))[0]

    def trigger(self) -> None:
        """Latch a shot at the current pose and contact."""
        T, film = self._latch()
        self._poses.append(T)
        self._films.append(film)

    @property
    def pending(self) -> int:
        """Latched shots not yet collected."""
        return len(self._poses)

    def collect(self) -> list[AScan]:
        """A-scans of every latched shot, in trigger order; clears the buffer."""
        out: list[AScan] = []
        poses, films = self._poses, self._films
        self._poses, self._films = [], []
        for i in range(0, len(poses), self.batch):
            P = np.asarray(poses[i : i + self.batch])
            F = np.asarray(films[i : i + self.batch])
            out.extend(self._ascans(P, self._synthesise(P, F)))
        return out

    def film_at(self, T_base_tcp: F64, force_n: float = 50.0) -> F64:
        """Film (K,) [m] under the beam for a pose in contact (ground truth, for tests)."""
        T = np.asarray(T_base_tcp, dtype=np.float64)
        return self._filmc.film_m(T, self.sim.beam_points_base(T), force_n, True)


_NOISE_BLOCK = 512


class TcpLaserArray:
    """The tool's three lasers on a live tcp pose (implements ``backend.hardware.LaserArray``).

    The HG-C1030 model of :func:`sim.lasers.cast_lasers` (30 ± 5 mm window, NaN outside,
    Gaussian range noise), vectorised: the beams are fixed in the tcp frame, so one read
    is one matrix product and one ray cast.

    Args:
        world: The built scene.
        station: Station whose base frame ``tcp_pose`` refers to.
        tool: Tool calibration (laser frames, window, accuracy).
        tcp_pose: Callable returning the live ``T_base_tcp`` (4, 4).
        rng: Noise source.
    """

    def __init__(
        self,
        world: World,
        station: int,
        tool: ToolCalibration,
        tcp_pose: Callable[[], F64],
        rng: np.random.Generator,
    ) -> None:
        self.world = world
        self.tcp_pose = tcp_pose
        self.rng = rng
        T_tcp_laser = invert_T(tool.T_flange_tcp)[None] @ np.asarray(tool.T_flange_laser, float)
        self._o_tcp = np.ascontiguousarray(T_tcp_laser[:, :3, 3])
        self._d_tcp = np.ascontiguousarray(T_tcp_laser[:, :3, 2])
        self._T_cell_base = world.T_cell_base[station]
        self.range_m = float(tool.laser_range)
        self.tolerance_m = float(tool.laser_range_tolerance)
        self.accuracy_m = float(tool.laser_accuracy)
        self._rays = world.ray_batch(len(self._o_tcp))
        self._noise = np.zeros((0, len(self._o_tcp)))
        self._next = 0

    def read(self) -> LaserReading:
        T = self._T_cell_base @ self.tcp_pose()
        R, p = T[:3, :3], T[:3, 3]
        t = self._rays.distances(self._o_tcp @ R.T + p, self._d_tcp @ R.T)
        if self._next == len(self._noise):
            # Drawn in blocks: the same stream as one normal per beam per read, far cheaper.
            self._noise = self.rng.normal(0.0, self.accuracy_m, (_NOISE_BLOCK, len(t)))
            self._next = 0
        noise = self._noise[self._next]
        self._next += 1
        d = t + noise
        d[np.abs(t - self.range_m) > self.tolerance_m] = np.nan  # also a miss (inf)
        pts = self._o_tcp + self._d_tcp * d[:, None]
        return LaserReading(distances_m=d, points_tcp=pts)


class FaultyRobot:
    """A Robot whose measured wrench carries an injected force spike.

    Everything else (``pose_fn``, ``add_sync_callback``, ``reset`` …) is the inner robot's.

    Args:
        inner: The robot to wrap.
        spike: ``(t_start_s, duration_s, extra_force_n)``.
    """

    def __init__(self, inner: Any, spike: tuple[float, float, float]) -> None:
        self.inner = inner
        self.spike = spike

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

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
        robot: The Robot (``sim.physics.SimRobot``, possibly wrapped with faults).
        lasers: The LaserArray (possibly with blocked beams).
        probe: The UT probe.
        contact: Callable returning the ground-truth :class:`ContactTruth`.
        mesh_base: True part surface in the base frame.
        physics: The MuJoCo physics cell (``sim.physics.PhysicsCell``).
        couplant: The couplant film model.
    """

    scene: Scene
    world: World
    station: int
    tool: ToolCalibration
    robot: Any
    lasers: Any
    probe: TriggeredUtProbe
    contact: Callable[[], ContactTruth]
    mesh_base: trimesh.Trimesh
    physics: Any = None
    couplant: CouplantFilm | None = None
    extras: dict[str, Any] = field(default_factory=dict)

    @property
    def sim_robot(self) -> Any:
        """The unwrapped ``SimRobot``."""
        return self.robot.inner if isinstance(self.robot, FaultyRobot) else self.robot

    def reset_robot(self, q: ArrayLike) -> None:
        """Put the (unwrapped) robot at rest at ``q`` (6,) [rad], time zero."""
        self.sim_robot.reset(np.asarray(q, dtype=np.float64))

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
    q0: ArrayLike | None = None,
    seed: int = 0,
    friction: float | Callable[[F64], F64] = 0.25,
    faults: Faults | None = None,
    ut: UtProbeConfig | None = None,
    couplant: CouplantModel | None = None,
    patch: Any = None,
) -> SimCell:
    """Assemble the simulated scanning cell (MuJoCo physics) for a scene and station.

    Args:
        scene: A scene, a built-in scene name or a scene file path.
        station: Station index or name.
        q0: Initial joint positions (6,) [rad]; default :data:`Q_REF`.
        seed: Seed of every noise source.
        friction: Coulomb μ or a friction map of base-frame points (N, 3) → (N,).
        faults: Injected faults.
        ut: UT probe settings; default :data:`CELL_UT`.
        couplant: Couplant film model.
        patch: ``sim.physics.ContactPatch`` where the part's contact height field goes
            (default: the physics cell's choice, the surface within reach).
    """
    from .physics import ContactParams, SimRobot, build_physics

    sc = scene if isinstance(scene, Scene) else load_scene(str(scene))
    world = build_world(sc)
    k = sc.station_index(station)
    tool = load_tool_calibration("cw_probe")
    q_init = Q_REF.copy() if q0 is None else np.asarray(q0, dtype=np.float64)
    rng = np.random.default_rng(seed)
    cm = couplant or CouplantModel(seed=seed)
    pc = build_physics(sc, k, patch=patch, params=ContactParams(friction=friction))
    mj = SimRobot(pc, q0=q_init, seed=seed)
    lasers: Any = TcpLaserArray(world, k, tool, mj.pose_fn("tcp"), rng)

    def contact() -> ContactTruth:
        cs = pc.contact_state(collisions=False)
        return ContactTruth(
            cs.in_contact,
            cs.normal_force_n,
            cs.point_base,
            cs.normal_base,
            cs.probe_compression_m,
        )

    part = world.part
    T_part_base = invert_T(world.T_base_cell(k) @ world.T_cell_part)

    def structure(points_base: F64) -> Any:
        return part.structure_at(transform_points(T_part_base, points_base))

    film = CouplantFilm(world, k, tool, cm)
    probe = TriggeredUtProbe(
        mj.pose_fn("tcp"),
        structure,
        film,
        contact,
        rng=np.random.default_rng(seed + 1),
        config=ut or CELL_UT,
    )
    f = faults or Faults()
    if f.blocked_lasers:
        lasers = BlockedLasers(lasers, f.blocked_lasers)
    robot: Any = mj
    if f.force_spike is not None:
        robot = FaultyRobot(mj, f.force_spike)
    return SimCell(
        sc, world, k, tool, robot, lasers, probe, contact, world.part_mesh_in_base(k), pc, film
    )


def reference_configuration(p_base: ArrayLike) -> F64:
    """:data:`Q_REF` turned about joint 1 to face a base-frame point (3,) (branch choice)."""
    p = np.asarray(p_base, dtype=np.float64)
    q = Q_REF.copy()
    # At Q_REF the tcp lies at azimuth ≈ atan2(-0.174, -0.691) in the base frame.
    q[0] += np.arctan2(p[1], p[0]) - np.arctan2(-0.174, -0.691)
    q[0] = (q[0] + np.pi) % (2 * np.pi) - np.pi
    return q


def fire_batch(probe: TriggeredUtProbe, poses: F64, force_n: float = 50.0) -> list[AScan]:
    """A-scans at several poses in contact without moving (for tests of the gates)."""
    P = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    films = np.stack([probe.film_at(T, force_n) for T in P])
    return probe._ascans(P, probe._synthesise(P, films))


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


def start_configuration(cell: SimCell, plan: Any, standoff_m: float = 0.05) -> F64:
    """Where a scan of ``plan`` (a ``backend.control.ScanPlan``) starts (6,) [rad].

    The plan's approach start if it has one; else the configuration ``standoff_m`` back
    along the tool axis from the first tool pose, on the branch of the first joint-path
    configuration (a planner plan whose approach could not be planned).
    """
    if len(plan.approach):
        return np.asarray(plan.approach[0], dtype=np.float64)
    T = (
        plan.tool_poses[0].copy()
        if plan.tool_poses is not None
        else make_T(np.eye(3), plan.points_base[0])
    )
    T[:3, 3] -= standoff_m * T[:3, 2]
    ref = plan.joint_path[0] if plan.joint_path is not None else reference_configuration(T[:3, 3])
    q = _nearest(ik_tcp(T, cell.tool).q[0], ref)
    if not np.all(np.isfinite(q)):
        raise SimError("no configuration above the plan's first waypoint")
    return np.asarray(q, dtype=np.float64)


@dataclass(frozen=True)
class PlannedRoi:
    """A plan made by ``backend.planning`` from a simulated capture of a station.

    Attributes:
        plan: The ``plan.json`` document.
        capture: The ``sim.capture.Capture``.
        roi_polygon_px: The operator's rectangle (4, 2) [px].
        size_m: Requested surface extent (width, height) [m].
        plan_time_s: Wall time of the planner [s].
    """

    plan: dict[str, Any]
    capture: Any
    roi_polygon_px: F64
    size_m: tuple[float, float]
    plan_time_s: float


def plan_station_roi(
    scene: Scene | str,
    station: int | str,
    size_m: tuple[float, float],
    *,
    distance_m: float = 1.0,
    center_px: tuple[float, float] | None = None,
    seed: int = 0,
    **plan_options: Any,
) -> PlannedRoi:
    """Capture a station (``sim.capture.capture_station``) and plan an ROI of about
    ``size_m`` of surface around the image centre with the real planner
    (``backend.planning.plan.make_plan``, through the capture-format round trip).

    Args:
        scene: Scene or name.
        station: Station index or name.
        size_m: Surface extent (width along image u, height along v) [m].
        distance_m: Camera stand-off of the capture [m].
        center_px: ROI centre (u, v) [px]; default the image centre.
        seed: Capture noise seed.
        **plan_options: Passed to ``make_plan`` (spacing_m, step_m, …).
    """
    import tempfile
    import time

    from backend.perception.capture import load_capture
    from backend.perception.roi import Roi, rectangle
    from backend.planning.plan import make_plan

    from .capture import capture_station, write_capture

    sim_cap = capture_station(scene, station, distance=distance_m, seed=seed)
    with tempfile.TemporaryDirectory() as tmp:
        write_capture(sim_cap, tmp)
        cap = load_capture(tmp)
    z = float(np.median(cap.depth_m[cap.depth_m > 0]))
    f = float(cap.intrinsics.K[0, 0])
    w, h = size_m[0] * f / z, size_m[1] * f / z
    cu, cv = center_px or (cap.intrinsics.width / 2, cap.intrinsics.height / 2)
    poly = rectangle(cu - w / 2, cv - h / 2, cu + w / 2, cv + h / 2)
    t0 = time.perf_counter()
    plan = make_plan(cap, Roi((poly,)), seed=seed, **plan_options)
    return PlannedRoi(
        plan.to_dict(),
        sim_cap,
        poly,
        (float(size_m[0]), float(size_m[1])),
        time.perf_counter() - t0,
    )


def roi_true_surface(cell: SimCell, capture: Any, polygon_px: F64, stride_px: int = 3) -> F64:
    """The true part surface (M, 3) [m, base frame] the operator's ROI polygon selects.

    Every ``stride_px``-th pixel inside the polygon is cast from the capture's camera onto
    the true scene; hits on the part are kept (what the operator saw and selected).
    """
    from backend.perception.roi import Roi

    K = np.asarray(capture.K, dtype=np.float64)
    H, W = capture.depth_m.shape
    mask = Roi((np.asarray(polygon_px, dtype=np.float64),)).mask(W, H)
    vi, ui = np.nonzero(mask[::stride_px, ::stride_px])
    u, v = ui * stride_px + 0.5, vi * stride_px + 0.5
    rays_cam = np.column_stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones(len(u))])
    rays_cam /= np.linalg.norm(rays_cam, axis=1, keepdims=True)
    T_cell_cam = cell.world.T_cell_base[cell.station] @ np.asarray(capture.T_base_camera)
    d = rays_cam @ T_cell_cam[:3, :3].T
    o = np.broadcast_to(T_cell_cam[:3, 3], d.shape)
    hits = cell.world.cast(np.ascontiguousarray(o), np.ascontiguousarray(d))
    ok = (hits.geometry == 0) & np.isfinite(hits.t)
    p_cell = o[ok] + hits.t[ok, None] * d[ok]
    return transform_points(cell.world.T_base_cell(cell.station), p_cell)


class TruthLog:
    """Ground-truth contact after every control period (a ``SimRobot`` sync callback).

    Attributes:
        in_contact: Per period, the face touches the part.
        normal_force_n: Per period, the true normal force [N].
    """

    def __init__(self, cell: SimCell) -> None:
        self._pc = cell.physics
        self.in_contact: list[bool] = []
        self.normal_force_n: list[float] = []
        cell.sim_robot.add_sync_callback(self._on_sync)

    def _on_sync(self, state: RobotState) -> None:
        cs = self._pc.contact_state(collisions=False)
        self.in_contact.append(bool(cs.in_contact))
        self.normal_force_n.append(float(cs.normal_force_n))


def truth_metrics(
    cell: SimCell,
    telemetry: dict[str, Any],
    truth: TruthLog,
    roi_surface_base: F64 | None = None,
) -> dict[str, float]:
    """Acceptance numbers of a scan against the simulated ground truth.

    Args:
        cell: The cell the scan ran in.
        telemetry: ``Recorder.telemetry()`` of the run (rows aligned with ``truth``).
        truth: The ground-truth log recorded during the run.
        roi_surface_base: True surface points (M, 3) of the planned ROI, for coverage.

    Returns:
        ``contact_held_fraction`` (of the scan path length, true contact at both ends of
        each step), ``force_true_mean_n``/``force_true_std_n`` and ``force_ft_mean_n``/
        ``force_ft_std_n`` over the scan stage, ``normal_error_true_deg_p95``/``_max``
        (tool z against the true normal at the tcp), ``roi_covered_fraction`` (ROI
        surface within half the probe face of the contact path) and
        ``path_length_m``.
    """
    scan = np.asarray(telemetry["stage"]) == 3
    n = len(scan)
    ic = np.asarray(truth.in_contact[-n:], dtype=bool)
    fn = np.asarray(truth.normal_force_n[-n:], dtype=np.float64)
    T = np.asarray(telemetry["T_base_tcp"])
    p = T[scan, :3, 3]
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    c = ic[scan]
    both = c[1:] & c[:-1]
    # Steps between scan rows of different stages (a transfer) are not path.
    idx = np.flatnonzero(scan)
    contiguous = np.diff(idx) == 1
    total = float(seg[contiguous].sum())
    held = float(seg[contiguous & both].sum())
    z = T[scan, :3, 2]
    nt = cell.true_normals_base(p)
    err = np.degrees(np.arccos(np.clip(-(z * nt).sum(axis=1), -1.0, 1.0)))
    f_ft = -np.asarray(telemetry["wrench"])[scan, 2]
    out = {
        "path_length_m": total,
        "contact_held_fraction": held / total if total > 0 else float("nan"),
        "force_true_mean_n": float(fn[scan].mean()),
        "force_true_std_n": float(fn[scan].std()),
        "force_ft_mean_n": float(f_ft.mean()),
        "force_ft_std_n": float(f_ft.std()),
        "normal_error_true_deg_p95": float(np.percentile(err, 95)),
        "normal_error_true_deg_max": float(err.max()),
    }
    if roi_surface_base is not None and len(roi_surface_base):
        from scipy.spatial import cKDTree

        path = p[c]
        d, _ = cKDTree(path).query(roi_surface_base)
        half = 0.5 * float(min(cell.tool.probe_face_size))
        out["roi_covered_fraction"] = float((d <= half).mean())
        out["roi_points"] = float(len(roi_surface_base))
    return out


__all__ = [
    "CELL_UT",
    "Q_REF",
    "BlockedLasers",
    "ContactTruth",
    "CouplantFilm",
    "CouplantModel",
    "Faults",
    "FaultyRobot",
    "PlannedRoi",
    "SimCell",
    "TcpLaserArray",
    "TriggeredUtProbe",
    "TruthLog",
    "build_cell",
    "fire_batch",
    "make_T",
    "plan_station_roi",
    "reference_configuration",
    "roi_true_surface",
    "start_configuration",
    "truth_metrics",
    "truth_raster_plan",
]
