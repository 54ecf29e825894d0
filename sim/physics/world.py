"""The MuJoCo cell: UR10e + tool from ``backend.robot``, the part and obstacles in a station's base frame.

MuJoCo's world frame *is* the station's robot base frame. The part is a height field laid
over the scanned region (:mod:`sim.physics.surface`), obstacles are convex mesh geoms. The
probe face collides through a grid of small spheres in its contact plane (a box face on
height-field prisms is a degenerate convex pair and chatters); sliding friction is a
regularised Coulomb force applied outside the solver (see :mod:`sim.physics.contact`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray

from backend.core.transforms import make_T, matrix_from_quat_wxyz, quat_wxyz_from_matrix
from backend.robot import JOINT_NAMES, ToolCalibration, load_tool_calibration

from .contact import ContactSolver, ContactState
from .errors import PhysicsError
from .surface import ContactPatch, HeightField, auto_patch, heightfield_from_mesh
from .tiles import PARKED, TileGrid, TileWindow

F64 = NDArray[np.float64]
FrictionFn = Callable[[F64], F64]

#: Collision bits (contype, conaffinity). Robot geoms never touch each other; the face
#: proxies touch the contact tiles, obstacles and a convex part; the other robot geoms
#: touch the height field, obstacles and a convex part (collision ground truth) only with
#: ``ContactParams.robot_collisions`` (otherwise ``PhysicsCell.robot_collisions`` checks
#: them on demand).
_ROBOT_BITS = (1, 0)
_PROXY_BITS = (2, 0)
_HFIELD_BITS = (0, 1)
_TILE_BITS = (0, 2)
_SOLID_BITS = (0, 3)


@dataclass(frozen=True)
class ContactParams:
    """Contact model parameters (MuJoCo ``solref``/``solimp`` and our friction law).

    Attributes:
        timestep_s: Physics step [s]; the 500 Hz control period is an integer multiple.
        solref: (timeconst [s], dampratio); timeconst ≥ 2 steps keeps the contact stable.
        solimp: (dmin, dmax, width [m], midpoint, power).
        friction: Coulomb coefficient μ, or a function of contact points (N, 3) in the base
            frame returning (N,) μ (a friction map for the surface-quality layer).
        slip_eps_m_s: Speed below which friction is regularised (linear in slip) [m/s].
        face_grid: Proxy spheres per side of the probe face.
        face_sphere_radius_m: Proxy sphere radius [m].
        tile_window: Contact tiles per side of the window that follows the probe.
        tile_stride: Height-field cells per contact tile side.
        robot_collisions: Collide the arm and tool geoms (other than the face) with the part
            and obstacles in every physics step. The arm is kinematic, so those contacts
            move nothing; they are ground truth only, and cost 5-25 µs per control period
            (the arm over a flat part reaches into the height field's bounding box). Off:
            :meth:`PhysicsCell.robot_collisions` checks the same pairs on demand.
    """

    timestep_s: float = 0.001
    solref: tuple[float, float] = (0.002, 1.0)
    solimp: tuple[float, float, float, float, float] = (0.95, 0.99, 0.0005, 0.5, 2.0)
    friction: float | FrictionFn = 0.25
    slip_eps_m_s: float = 1e-3
    face_grid: int = 5
    face_sphere_radius_m: float = 0.001
    tile_window: int = 11
    tile_stride: int = 1
    robot_collisions: bool = False


def _mesh_to_spec(spec: mujoco.MjSpec, name: str, mesh: trimesh.Trimesh) -> None:
    spec.add_mesh(
        name=name,
        uservert=np.asarray(mesh.vertices, dtype=np.float64).ravel().tolist(),
        userface=np.asarray(mesh.faces, dtype=np.int32).ravel().tolist(),
    )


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


def _find(model: mujoco.MjModel, obj: mujoco.mjtObj, name: str) -> int:
    i = int(mujoco.mj_name2id(model, obj, name))
    if i < 0:
        raise PhysicsError(f"the robot MJCF has no {obj.name[6:].lower()} named {name!r}")
    return i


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
        self.arm_joint_ids = np.array([_find(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in JOINT_NAMES])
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
        self.tcp_site_id = _find(m, mujoco.mjtObj.mjOBJ_SITE, "tcp")
        self.flange_body_id = _find(m, mujoco.mjtObj.mjOBJ_BODY, "wrist_3_link")
        self.face_geom_id = _find(m, mujoco.mjtObj.mjOBJ_GEOM, "probe_face")
        proxy = np.array([_find(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in proxy_names])
        env = np.array([_find(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in env_names])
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
            bodies = [_find(m, mujoco.mjtObj.mjOBJ_BODY, f"contact_tile_{k}") for k in range(W * W)]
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
        return self.data.qpos[self._qpos_ix].copy()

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
                m.geom_contype[rid], m.geom_contype[pid] = _ROBOT_BITS[0], 0
                m.body_contype[pb] = 0
                m.body_contype[rb] |= _ROBOT_BITS[0]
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


def _add_face_proxies(
    spec: mujoco.MjSpec, robot_model: mujoco.MjModel, tool: ToolCalibration, params: ContactParams
) -> list[str]:
    """Spheres whose lowest points span the probe face's contact plane; returns their names."""
    m = robot_model
    g = _find(m, mujoco.mjtObj.mjOBJ_GEOM, "probe_face")
    body_name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.geom_bodyid[g]))
    # Each proxy gets a massless child body of its own (no joint: welded to the probe, same
    # motion and dynamics), so broadphase pairs each sphere directly with the few tiles under
    # it: one body holding all proxies costs a midphase (BVH) traversal per tile under the
    # face, ~40 % of the collision time on the plate. The probe's other geoms keep the
    # robot collision bits.
    parent = spec.body(body_name)
    half = m.geom_size[g].copy()
    R = matrix_from_quat_wxyz(m.geom_quat[g])
    # Which face of the box is the contact side: the one along tool +z (into the part).
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    tcp = _find(m, mujoco.mjtObj.mjOBJ_SITE, "tcp")
    z_tool_in_geom = d.geom_xmat[g].reshape(3, 3).T @ d.site_xmat[tcp].reshape(3, 3)[:, 2]
    axis = int(np.argmax(np.abs(z_tool_in_geom)))
    sign = float(np.sign(z_tool_in_geom[axis]))
    tang = [i for i in range(3) if i != axis]
    r = params.face_sphere_radius_m
    n = params.face_grid
    names = []
    for i, a in enumerate(np.linspace(-half[tang[0]] + r, half[tang[0]] - r, n)):
        for j, b in enumerate(np.linspace(-half[tang[1]] + r, half[tang[1]] - r, n)):
            p_geom = np.zeros(3)
            p_geom[tang[0]], p_geom[tang[1]], p_geom[axis] = a, b, sign * (half[axis] - r)
            name = f"probe_face_proxy_{i}_{j}"
            body = parent.add_body(name=name)
            body.add_geom(
                name=name,
                type=mujoco.mjtGeom.mjGEOM_SPHERE,
                size=[r, 0, 0],
                pos=(m.geom_pos[g] + R @ p_geom).tolist(),
                density=0.0,
                contype=_PROXY_BITS[0],
                conaffinity=_PROXY_BITS[1],
                condim=1,
                priority=2,
                solref=list(params.solref),
                solimp=list(params.solimp),
                group=3,
            )
            names.append(name)
    return names


def compose_spec(
    robot_mjcf: str,
    *,
    tool: ToolCalibration,
    mesh_base: trimesh.Trimesh,
    obstacles_base: list[tuple[str, trimesh.Trimesh]],
    patch: ContactPatch | None,
    params: ContactParams,
) -> tuple[mujoco.MjSpec, HeightField | None, list[str], list[str]]:
    """Robot MJCF + part + obstacles as one spec (see :func:`build_physics`).

    Returns:
        The spec, the height field (None for a convex part), proxy and environment geom names.
    """
    spec = mujoco.MjSpec.from_string(robot_mjcf)
    robot_model = spec.compile()
    spec.option.timestep = params.timestep_s
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    # The arm is kinematic: actuators stay idle, joints get a large armature so contact
    # forces do not feed back into arm accelerations that are overwritten anyway.
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_ACTUATION.value
    # Nothing reads MuJoCo's sensors (the F/T is computed from the contacts), and the
    # force/torque sensors would cost an mj_rnePostConstraint every step.
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_SENSOR.value
    for j in spec.joints:
        if j.name in JOINT_NAMES:
            j.armature = 1e4
            j.damping = [0.0, 0.0, 0.0]
    for gm in spec.geoms:
        gm.contype, gm.conaffinity = _ROBOT_BITS if params.robot_collisions else (0, 0)
        if gm.name == "probe_face":
            gm.contype, gm.conaffinity = 0, 0  # the proxies collide in its place
    proxy_names = _add_face_proxies(spec, robot_model, tool, params)

    env_names: list[str] = []
    env_kw = {"solref": list(params.solref), "solimp": list(params.solimp), "condim": 1}
    hf: HeightField | None = None
    if mesh_base.is_watertight and mesh_base.is_convex:
        _mesh_to_spec(spec, "part_mesh", mesh_base)
        spec.worldbody.add_geom(
            name="part",
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname="part_mesh",
            contype=_SOLID_BITS[0],
            conaffinity=_SOLID_BITS[1],
            **env_kw,
        )
    else:
        hf = heightfield_from_mesh(mesh_base, patch or auto_patch(mesh_base))
        nrow, ncol = hf.heights.shape
        spec.add_hfield(
            name="part_hfield",
            nrow=nrow,
            ncol=ncol,
            size=[hf.half_size[0], hf.half_size[1], hf.z_range, 0.02],
            userdata=hf.normalised().ravel().astype(np.float32).tolist(),
        )
        T = hf.T_base_patch @ make_T(np.eye(3), [0.0, 0.0, hf.z_min])
        spec.worldbody.add_geom(
            name="part",
            type=mujoco.mjtGeom.mjGEOM_HFIELD,
            hfieldname="part_hfield",
            pos=T[:3, 3].tolist(),
            quat=quat_wxyz_from_matrix(T[:3, :3]).tolist(),
            rgba=[0.85, 0.85, 0.8, 1.0],
            contype=_HFIELD_BITS[0],
            conaffinity=_HFIELD_BITS[1],
            **env_kw,
        )
        grid = TileGrid(hf, params.tile_stride)
        for k in range(params.tile_window**2):
            body = spec.worldbody.add_body(
                name=f"contact_tile_{k}", mocap=True, pos=PARKED.tolist()
            )
            body.add_geom(
                name=f"contact_tile_{k}",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=grid.half_extents.tolist(),
                rgba=[0.3, 0.7, 0.3, 0.5],
                group=3,
                contype=_TILE_BITS[0],
                conaffinity=_TILE_BITS[1],
                **env_kw,
            )
            env_names.append(f"contact_tile_{k}")
    env_names.append("part")
    for i, (name, mesh) in enumerate(obstacles_base):
        mname = f"obstacle_{i}_mesh"
        _mesh_to_spec(spec, mname, mesh)
        gname = f"obstacle_{i}_{name}"
        spec.worldbody.add_geom(
            name=gname,
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname=mname,
            rgba=[0.5, 0.5, 0.5, 1.0],
            contype=_SOLID_BITS[0],
            conaffinity=_SOLID_BITS[1],
            **env_kw,
        )
        env_names.append(gname)
    return spec, hf, proxy_names, env_names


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
