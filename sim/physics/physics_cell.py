"""The MuJoCo cell of one station: the compiled model and the state stepping it.

:func:`build_physics` composes the station's model (:mod:`sim.physics.station_model`)
and compiles it into a :class:`PhysicsCell`: the arm is driven kinematically (a
position-controlled industrial arm), the sprung probe, its contact and the wrench are
dynamic; sliding friction is a regularised Coulomb force applied outside the solver
(see :mod:`sim.physics.contact`). Poses are in the base frame (= MuJoCo's world frame).
"""

from __future__ import annotations

import mujoco
import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray

from backend.core.arrays import F64
from backend.robot import JOINT_NAMES, ToolCalibration, load_tool_calibration

from .contact import ContactSolver, ContactState
from .errors import PhysicsError
from .station_model import ROBOT_BITS, ContactParams, compose_spec, find_id
from .surface import ContactPatch, HeightField
from .tiles import TileGrid, TileWindow


def _as_slice(adr: NDArray[np.int64]) -> slice | NDArray[np.int64]:
    if np.array_equal(adr, np.arange(adr[0], adr[0] + len(adr))):
        return slice(int(adr[0]), int(adr[0]) + len(adr))
    return adr


def _pose(xmat: F64, xpos: F64) -> F64:
    T = np.empty((4, 4))
    T[:3, :3] = xmat.reshape(3, 3)
    T[:3, 3] = xpos
    T[3] = (0.0, 0.0, 0.0, 1.0)
    return T


class PhysicsCell:
    """A compiled MuJoCo model of one station and the state stepping it.

    Build with :func:`build_physics`. The arm is driven kinematically by :meth:`advance`
    (a position-controlled industrial arm); the sprung probe, its contact and the wrench
    are dynamic.

    Attributes:
        model: The compiled model (world frame = robot base frame).
        data: Its state.
        tool: The tool calibration the MJCF was generated from.
        mesh_base: The true part surface in the base frame (ground truth).
        heightfield: The sampled contact surface, or None for a convex part.
        params: Contact parameters.
    """

    def __init__(
        self,
        spec: mujoco.MjSpec,
        *,
        tool: ToolCalibration,
        mesh_base: trimesh.Trimesh,
        heightfield: HeightField | None,
        params: ContactParams,
        proxy_names: list[str],
        env_names: list[str],
    ) -> None:
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.tool = tool
        self.mesh_base = mesh_base
        self.heightfield = heightfield
        self.params = params
        m = self.model
        self.arm_joint_ids = np.array(
            [find_id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in JOINT_NAMES]
        )
        self.arm_qpos_adr = m.jnt_qposadr[self.arm_joint_ids].copy()
        self.arm_dof_adr = m.jnt_dofadr[self.arm_joint_ids].copy()
        # Contiguous addresses (the usual case) index as slices: much cheaper per step.
        self._qpos_ix: slice | NDArray[np.int64] = _as_slice(self.arm_qpos_adr)
        self._dof_ix: slice | NDArray[np.int64] = _as_slice(self.arm_dof_adr)
        slides = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE.value]
        if len(slides) != 1:
            raise PhysicsError(
                f"the robot MJCF must have one slide joint (the probe), has {len(slides)}"
            )
        self.probe_joint_id = slides[0]
        self.probe_qpos_adr = int(m.jnt_qposadr[slides[0]])
        self.probe_dof_adr = int(m.jnt_dofadr[slides[0]])
        self.probe_body_id = int(m.jnt_bodyid[slides[0]])
        self.tcp_site_id = find_id(m, mujoco.mjtObj.mjOBJ_SITE, "tcp")
        self.flange_body_id = find_id(m, mujoco.mjtObj.mjOBJ_BODY, "wrist_3_link")
        self.face_geom_id = find_id(m, mujoco.mjtObj.mjOBJ_GEOM, "probe_face")
        proxy = np.array([find_id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in proxy_names])
        env = np.array([find_id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in env_names])
        robot = np.ones(m.ngeom, dtype=bool)
        robot[proxy] = robot[env] = robot[self.face_geom_id] = False
        #: The arm and tool geoms that can collide with the environment (not the face).
        self.robot_geom_ids = np.flatnonzero(robot)
        self._check_data: mujoco.MjData | None = None
        self.contacts = ContactSolver(
            m,
            self.data,
            probe_body_id=self.probe_body_id,
            proxy_geom_ids=proxy,
            env_geom_ids=env,
            friction=params.friction,
            slip_eps_m_s=params.slip_eps_m_s,
        )
        self.tiles: TileWindow | None = None
        if heightfield is not None:
            W = params.tile_window
            bodies = [
                find_id(m, mujoco.mjtObj.mjOBJ_BODY, f"contact_tile_{k}") for k in range(W * W)
            ]
            mocap = np.array([m.body_mocapid[b] for b in bodies], dtype=np.int64)
            self.tiles = TileWindow(TileGrid(heightfield, params.tile_stride), mocap, W)
        self._nsteps: dict[float, int] = {}
        self._jac = np.zeros((6, m.nv))
        self.reset(np.zeros(6))
        self._probe_sign = self._slide_sign()

    @property
    def timestep_s(self) -> float:
        """Physics step [s]."""
        return float(self.model.opt.timestep)

    def reset(self, q: ArrayLike) -> None:
        """Put the arm at ``q`` (6,) [rad] at rest, the probe uncompressed, time zero."""
        mujoco.mj_resetData(self.model, self.data)
        self.set_arm(np.asarray(q, dtype=np.float64), np.zeros(6))
        mujoco.mj_forward(self.model, self.data)
        if self.tiles is not None:
            self.tiles.reset()
            self.tiles.follow(self.data, self.data.geom_xpos[self.face_geom_id])
            mujoco.mj_forward(self.model, self.data)
        self.contacts.clear()

    def set_arm(self, q: F64, qd: F64) -> None:
        """Overwrite the arm's joint positions (6,) [rad] and velocities (6,) [rad/s]."""
        self.data.qpos[self._qpos_ix] = q
        self.data.qvel[self._dof_ix] = qd

    def advance(self, q0: F64, qd: F64, duration_s: float, q1: F64 | None = None) -> None:
        """Step the physics for ``duration_s`` with the arm moving from ``q0`` at ``qd``.

        The whole interval is one ``mj_step(model, data, nstep)`` call: the arm joints'
        1e4 armature keeps them on ``q0 + qd·t`` to ~1e-8 rad over a control period (the
        contact, gravity and bias torques barely accelerate them); at the end they are set
        exactly to ``q1`` and the kinematics refreshed.

        Args:
            q0: Arm joint positions (6,) at the start [rad].
            qd: Constant arm joint velocities (6,) over the interval [rad/s].
            duration_s: A whole number of physics steps [s].
            q1: The arm at the end (6,) [rad] if the caller has it (default ``q0 + qd·duration``).
        """
        n = self._nsteps.get(duration_s)
        if n is None:
            n = self._check_duration(duration_s)
        d = self.data
        if self.tiles is not None:
            self.tiles.follow(d, d.geom_xpos[self.face_geom_id])
        d.qpos[self._qpos_ix] = q0
        d.qvel[self._dof_ix] = qd
        mujoco.mj_step(self.model, d, n)
        self.contacts.collect()  # also sets the friction held over the next period
        d.qpos[self._qpos_ix] = q0 + qd * duration_s if q1 is None else q1
        d.qvel[self._dof_ix] = qd
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)

    def _check_duration(self, duration_s: float) -> int:
        dt = self.timestep_s
        n = round(duration_s / dt)
        if n < 1 or abs(n * dt - duration_s) > 1e-9:
            raise PhysicsError(
                f"duration must be a positive multiple of the physics step {dt} s, got {duration_s}"
            )
        self._nsteps[duration_s] = n
        return n

    # --- poses and ground truth -------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Simulated time [s]."""
        return float(self.data.time)

    @property
    def q(self) -> F64:
        """Arm joint positions (6,) [rad]."""
        q: F64 = self.data.qpos[self._qpos_ix].copy()
        return q

    def site_pose(self, site_id: int) -> F64:
        """Pose (4, 4) of a site in the base frame."""
        return _pose(self.data.site_xmat[site_id], self.data.site_xpos[site_id])

    def T_base_tcp(self) -> F64:
        """Calibrated tcp pose (4, 4) (the face centre at nominal compression)."""
        return self.site_pose(self.tcp_site_id)

    def T_base_flange(self) -> F64:
        """Flange pose (4, 4) (= the ``wrist_3_link`` frame)."""
        b = self.flange_body_id
        return _pose(self.data.xmat[b], self.data.xpos[b])

    def T_base_face(self) -> F64:
        """Pose (4, 4) of the sprung probe face geom now (moves with the spring)."""
        g = self.face_geom_id
        return _pose(self.data.geom_xmat[g], self.data.geom_xpos[g])

    @property
    def probe_compression_m(self) -> float:
        """Spring compression from rest [m] (> 0 when pushed in)."""
        return -float(self.data.qpos[self.probe_qpos_adr]) * self._probe_sign

    def tcp_jacobian(self) -> F64:
        """Geometric Jacobian (6, 6) of the tcp site in the base frame, rows [v; ω]."""
        J = self._jac
        mujoco.mj_jacSite(self.model, self.data, J[:3], J[3:], self.tcp_site_id)
        return J[:, self._dof_ix].copy()

    def contact_state(self, *, collisions: bool = True) -> ContactState:
        """Ground-truth contact of the probe with the part after the last step.

        Args:
            collisions: Fill ``ContactState.collisions`` (an extra collision pass when
                ``ContactParams.robot_collisions`` is off; loggers that only need the
                probe contact pass False and get an empty tuple).
        """
        names = self.robot_collisions() if collisions else ()
        return self.contacts.state(self.T_base_tcp(), self.probe_compression_m, names)

    def robot_collisions(self) -> tuple[str, ...]:
        """Names of the arm/tool geoms (other than the face) touching the part or obstacles now.

        From the last physics step when ``ContactParams.robot_collisions`` is on; otherwise
        one collision pass (kinematics + ``mj_collision``) on a scratch copy of the state,
        with the robot geoms switched on and the face proxies off.
        """
        m = self.model
        if self.params.robot_collisions:
            geoms: tuple[int, ...] = self.contacts.collision_geoms
        else:
            d = self._check_data
            if d is None:
                d = self._check_data = mujoco.MjData(m)
            d.qpos[:] = self.data.qpos
            d.mocap_pos[:] = self.data.mocap_pos
            d.mocap_quat[:] = self.data.mocap_quat
            # Geom bits and the compiled per-body unions the broadphase filters on.
            rid, pid = self.robot_geom_ids, self.contacts.proxy_geom_ids
            rb, pb = m.geom_bodyid[rid], m.geom_bodyid[pid]
            saved = [a.copy() for a in (m.geom_contype, m.body_contype)]
            try:
                m.geom_contype[rid], m.geom_contype[pid] = ROBOT_BITS[0], 0
                m.body_contype[pb] = 0
                m.body_contype[rb] |= ROBOT_BITS[0]
                mujoco.mj_kinematics(m, d)
                mujoco.mj_collision(m, d)
            finally:
                m.geom_contype[:], m.body_contype[:] = saved
            geoms = self.contacts.robot_side(d)
        return tuple(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}" for g in geoms)

    def contact_wrench_tcp(self, T_base_tcp: F64 | None = None) -> F64:
        """Wrench (6,) the environment exerts on the probe, about the tcp, in the tcp frame.

        Args:
            T_base_tcp: The current tcp pose if the caller has it (saves recomputing it).
        """
        return self.contacts.wrench_tcp(self.T_base_tcp() if T_base_tcp is None else T_base_tcp)

    def _slide_sign(self) -> float:
        # +1 when the slide axis points along tool +z (into the part), so compression < 0.
        # Both are fixed in the tool, so this is a constant of the model.
        axis_world = self.data.xaxis[self.probe_joint_id]
        return float(np.sign(np.dot(axis_world, self.T_base_tcp()[:3, 2])) or 1.0)


def build_physics(
    scene: object,
    station: int | str,
    *,
    tool: str = "cw_probe",
    seed: int = 0,
    patch: ContactPatch | None = None,
    params: ContactParams | None = None,
) -> PhysicsCell:
    """Compose the robot MJCF with the scene's part and obstacles in the station's base frame.

    Args:
        scene: A :class:`sim.scene.Scene` or a built-in scene name / file path.
        station: Station index or name.
        tool: Tool calibration name or path.
        seed: Kept for symmetry with the sensors (the physics itself draws no randomness).
        patch: Where the part's height field goes; default: the surface within reach.
        params: Contact parameters.

    Returns:
        The cell, arm at q = 0.
    """
    from backend.robot import mjcf_string
    from sim.scene import Scene, load_scene
    from sim.world import build_world

    del seed
    sc = scene if isinstance(scene, Scene) else load_scene(str(scene))
    world = build_world(sc)
    k = sc.station_index(station)
    T_base_cell = world.T_base_cell(k)
    cal = load_tool_calibration(tool)
    obstacles = []
    for o in world.obstacles:
        mesh = o.mesh.copy()
        mesh.apply_transform(T_base_cell)
        obstacles.append((o.name, mesh))
    params = params or ContactParams()
    spec, hf, proxies, env = compose_spec(
        mjcf_string(cal),
        tool=cal,
        mesh_base=world.part_mesh_in_base(k),
        obstacles_base=obstacles,
        patch=patch,
        params=params,
    )
    return PhysicsCell(
        spec,
        tool=cal,
        mesh_base=world.part_mesh_in_base(k),
        heightfield=hf,
        params=params,
        proxy_names=proxies,
        env_names=env,
    )


__all__ = ["PhysicsCell", "build_physics"]
