"""A complete simulated scanning cell: MuJoCo robot + F/T + lasers + UT probe, with faults.

:func:`build_cell` assembles, for a scene and station, everything the scan controller
(``backend.control``) needs behind the ``backend.hardware`` Protocols, on the MuJoCo
physics cell of :mod:`sim.physics` (probe–part contact is MuJoCo contact):

* ``robot``: :class:`sim.physics.SimRobot` (500 Hz, kinematic position-controlled arm,
  dynamic sprung probe and contact); its ``wrench_tcp`` is the F/T reading
  (:class:`sim.physics.SimForceTorqueSensor`, the part on the tool, pressing → Fz < 0).
* ``lasers``: :class:`sim.lasers.SimLaserArray`, the HG-C1030 model on the robot's live
  tcp pose (``SimRobot.pose_fn("tcp")``), ray cast against the true part.
* ``probe``: :class:`sim.triggered_probe.TriggeredUtProbe`, the CW probe on the live tcp
  pose with a couplant film computed from the *actual* probe pose, contact force and the
  true surface (:mod:`sim.couplant`).
* ``contact``: the ground-truth probe contact (:class:`sim.scan_truth.ContactTruth`).
* ``tapper``: with ``tool="tap_tester"``, :class:`sim.ndt.SimTapTester` on the live tcp
  pose, tapping the true part's structure (:meth:`sim.parts.part.Part.structure_at`) under
  its face; the arm then carries the tap-tester tool (its sprung 12 mm tapper tip is the
  MuJoCo contact body) and the UT probe is unused.

The plant (:mod:`sim.plant`, ``plant=``): ``"ideal"`` (the default for now; the acceptance
tests were measured on it) or ``"honest"`` / a :class:`sim.plant.PlantModel`: F/T noise and
drift per the UR10e datasheet, RTDE-like command latency and timestamp jitter, encoder
noise, and true laser mounts and tcp off the nominal calibration (``SimCell.tool`` stays the
nominal one, what the backend holds; ``SimCell.true_tool`` is where the lasers really are).

Fault injection (:mod:`sim.faults`): blocked lasers (never return) and a force spike
added to the measured wrench over a time window.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
import trimesh
from numpy.typing import ArrayLike

from backend.core.arrays import F64
from backend.core.transforms import invert_T, rotate_vectors, transform_points
from backend.robot import ToolCalibration, load_tool_calibration

from .couplant import CouplantFilm, CouplantModel
from .errors import SceneError
from .faults import BlockedLasers, Faults, FaultyRobot
from .lasers import SimLaserArray
from .ndt import SimTapTester, UtProbeConfig
from .physics import (
    ContactParams,
    ContactPatch,
    PhysicsCell,
    SimRobot,
    build_physics,
    surface_distance,
)
from .physics.press import Q_REF
from .plant import PlantModel, resolve_plant
from .scan_truth import ContactTruth
from .scene import Scene, load_scene
from .structure import LocalStructure
from .triggered_probe import TriggeredUtProbe
from .world import World, build_world

CELL_UT = UtProbeConfig(duration_s=38e-6)
"""The cell's UT settings: the default probe with a 38 µs record (front wall at ~14 µs, the
gates end by ~26 µs). 38 µs keeps the synthesis FFT at 4096 points; 40 µs needs 8192 and
makes each A-scan about 5× slower."""

CellTool = Literal["cw_probe", "tap_tester"]
"""The tools a cell can carry: the CW UT probe or the instrumented tap tester."""


@dataclass
class SimCell:
    """Everything a scan needs in one simulated station.

    Attributes:
        scene: The scene.
        world: Its built world.
        station: Station index.
        tool: Tool calibration.
        robot: The Robot (the MuJoCo robot, possibly wrapped with a force spike).
        lasers: The LaserArray (possibly with blocked beams).
        probe: The UT probe.
        contact: Callable returning the ground-truth probe contact.
        mesh_base: True part surface in the base frame.
        physics: The MuJoCo physics cell the robot steps.
        couplant: The couplant film under the UT beam.
        tapper: The tap tester on the tcp (``tool="tap_tester"`` cells), else None.
        plant: The plant model the cell was built with.
        true_tool: Where the lasers and tcp really are (``tool`` on the ideal plant).
    """

    scene: Scene
    world: World
    station: int
    tool: ToolCalibration
    robot: SimRobot | FaultyRobot
    lasers: SimLaserArray | BlockedLasers
    probe: TriggeredUtProbe
    contact: Callable[[], ContactTruth]
    mesh_base: trimesh.Trimesh
    physics: PhysicsCell
    couplant: CouplantFilm
    tapper: SimTapTester | None = None
    plant: PlantModel | None = None
    true_tool: ToolCalibration | None = None

    @property
    def sim_robot(self) -> SimRobot:
        """The unwrapped ``SimRobot``."""
        return self.robot.inner if isinstance(self.robot, FaultyRobot) else self.robot

    def reset_robot(self, q: ArrayLike) -> None:
        """Put the (unwrapped) robot at rest at ``q`` (6,) [rad], time zero."""
        self.sim_robot.reset(np.asarray(q, dtype=np.float64))

    def restore_robot(self, q: ArrayLike, *, force_n: float = 0.0) -> None:
        """Put the arm at rest at a recorded configuration ``q`` (6,) [rad], time zero, with
        the sprung probe compressed to hold the recorded pressing force ``force_n`` [N].

        What a resumed scan starts from after its worker (and this cell's state) died: a
        plain reset leaves the spring uncompressed, so an arm recorded pressing on the part
        would start with its face inside the part (5 mm at 50 N) and the contact would
        throw the probe. The arm's velocity, the couplant film and the controller's state
        are not restored.
        """
        import mujoco

        self.reset_robot(q)
        pc = self.physics
        if force_n <= 0.0:
            return
        j = pc.probe_joint_id
        k = float(pc.model.jnt_stiffness[j])
        lo, hi = (float(v) for v in pc.model.jnt_range[j])
        pc.data.qpos[pc.probe_qpos_adr] = np.clip(-force_n / k * pc._probe_sign, lo, hi)
        mujoco.mj_forward(pc.model, pc.data)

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
        return surface_distance(self.mesh_base, points_base)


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
    patch: ContactPatch | None = None,
    tool: CellTool = "cw_probe",
    plant: PlantModel | str = "ideal",
) -> SimCell:
    """Assemble the simulated scanning cell (MuJoCo physics) for a scene and station.

    Args:
        scene: A scene, a built-in scene name or a scene file path.
        station: Station index or name.
        q0: Initial joint positions (6,) [rad]; default ``sim.physics.press.Q_REF``.
        seed: Seed of every noise source.
        friction: Coulomb μ or a friction map of base-frame points (N, 3) → (N,).
        faults: Injected faults.
        ut: UT probe settings; default :data:`CELL_UT`.
        couplant: Couplant film model.
        patch: Where the part's contact height field goes (default: the physics cell's
            choice, the surface within reach).
        tool: ``cw_probe`` (the UT probe, default) or ``tap_tester`` (adds ``tapper``).
        plant: ``"ideal"`` (default), ``"honest"`` or a :class:`sim.plant.PlantModel`; its
            draws are seeded from ``seed``.
    """
    pm = resolve_plant(plant)
    sc = scene if isinstance(scene, Scene) else load_scene(str(scene))
    world = build_world(sc)
    k = sc.station_index(station)
    if tool not in ("cw_probe", "tap_tester"):
        raise SceneError(f"tool must be 'cw_probe' or 'tap_tester', got {tool!r}", field="tool")
    cal = load_tool_calibration(tool)
    q_init = Q_REF.copy() if q0 is None else np.asarray(q0, dtype=np.float64)
    rng = np.random.default_rng(seed)
    cm = couplant or CouplantModel(seed=seed)
    pc = build_physics(sc, k, tool=tool, patch=patch, params=ContactParams(friction=friction))
    mj = SimRobot(
        pc,
        q0=q_init,
        seed=seed,
        ft_noise=(pm.ft_sigma_force_n, pm.ft_sigma_torque_nm),
        ft_bias=(pm.ft_bias_force_n, pm.ft_bias_torque_nm),
        ft_drift=(pm.ft_drift_force_n_rt_s, pm.ft_drift_torque_nm_rt_s),
        latency_periods=pm.draw_latency(seed),
        timestamp_jitter_s=pm.timestamp_jitter_s,
        encoder_sigma_rad=pm.encoder_sigma_rad,
        plant_seed=int(np.random.SeedSequence([seed, 0x46542D]).generate_state(1)[0]),
    )
    true_cal = _true_tool(cal, pm, seed)
    if true_cal is cal:
        lasers: SimLaserArray | BlockedLasers = SimLaserArray(
            world, k, cal, mj.pose_fn("tcp"), rng, frame="tcp"
        )
    else:
        # The physics' probe sits at the nominal tcp; the true lasers are cast from the
        # flange and read out with the nominal calibration, as the backend does.
        lasers = SimLaserArray(world, k, true_cal, mj.pose_fn("flange"), rng, nominal=cal)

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

    def structure(points_base: F64) -> LocalStructure:
        return part.structure_at(transform_points(T_part_base, points_base))

    film = CouplantFilm(world, k, cal, cm)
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
    robot: SimRobot | FaultyRobot = mj
    if f.force_spike is not None:
        robot = FaultyRobot(mj, f.force_spike)
    tapper = None
    if tool == "tap_tester":
        tapper = SimTapTester(mj.pose_fn("tcp"), structure, rng=np.random.default_rng(seed + 2))
    return SimCell(
        sc,
        world,
        k,
        cal,
        robot,
        lasers,
        probe,
        contact,
        world.part_mesh_in_base(k),
        pc,
        film,
        tapper,
        pm,
        true_cal,
    )


def _true_tool(cal: ToolCalibration, pm: PlantModel, seed: int) -> ToolCalibration:
    """The true laser mounts of a plant (``cal`` itself when they are exact).

    :func:`sim.lasers.true_laser_tool` draws the mounts and a tcp offset along the tool
    axis; the physics' probe stays at the nominal tcp, so a probe ``d`` longer than drawn
    is the lasers ``d`` nearer the part relative to it: the tcp offset is moved onto the
    laser mounts and the true tcp kept nominal.
    """
    if pm.mounts_exact:
        return cal
    from dataclasses import replace

    from .lasers import true_laser_tool

    rng = np.random.default_rng([seed, 0x4D4F554E54])
    t = true_laser_tool(
        cal, rng, mount_m=pm.laser_mount_m, mount_rad=pm.laser_mount_rad, tcp_m=pm.tcp_m
    )
    shift = np.eye(4)
    shift[:3, 3] = np.asarray(cal.T_flange_tcp)[:3, 3] - np.asarray(t.T_flange_tcp)[:3, 3]
    lasers = shift[None] @ np.asarray(t.T_flange_laser)
    lasers.flags.writeable = False
    return replace(t, T_flange_laser=lasers, T_flange_tcp=cal.T_flange_tcp)


def reference_configuration(p_base: ArrayLike) -> F64:
    """``Q_REF`` turned about joint 1 to face a base-frame point (3,) (branch choice)."""
    p = np.asarray(p_base, dtype=np.float64)
    q = Q_REF.copy()
    # At Q_REF the tcp lies at azimuth ≈ atan2(-0.174, -0.691) in the base frame.
    q[0] += np.arctan2(p[1], p[0]) - np.arctan2(-0.174, -0.691)
    q[0] = (q[0] + np.pi) % (2 * np.pi) - np.pi
    return q


__all__ = ["CELL_UT", "SimCell", "build_cell", "reference_configuration"]
