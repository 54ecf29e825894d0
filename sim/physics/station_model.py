"""The MuJoCo model of one station: UR10e + tool MJCF, the part and obstacles in its base frame.

MuJoCo's world frame *is* the station's robot base frame. The part is a height field laid
over the scanned region (:mod:`sim.physics.surface`) with a window of contact tiles that
follows the probe (:mod:`sim.physics.tiles`), or one mesh geom when it is convex; obstacles are convex mesh
geoms. The probe face collides through a grid of small spheres in its contact plane (a box
face on height-field prisms is a degenerate convex pair and chatters). :class:`ContactParams`
holds the contact model's parameters, :func:`compose_spec` builds the spec that
:class:`sim.physics.PhysicsCell` compiles.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np
import trimesh

from backend.core.arrays import F64
from backend.core.transforms import make_T, matrix_from_quat_wxyz, quat_wxyz_from_matrix
from backend.robot import JOINT_NAMES, UR10E, ToolCalibration

from .errors import PhysicsError
from .surface import ContactPatch, HeightField, auto_patch, heightfield_from_mesh, tcp_reach
from .tiles import PARKED, TileGrid

FrictionFn = Callable[[F64], F64]

#: Collision bits (contype, conaffinity). Robot geoms never touch each other; the face
#: proxies touch the contact tiles, obstacles and a convex part; the other robot geoms
#: touch the height field, obstacles and a convex part (collision ground truth) only with
#: ``ContactParams.robot_collisions`` (otherwise ``PhysicsCell.robot_collisions`` checks
#: them on demand).
ROBOT_BITS = (1, 0)
_PROXY_BITS = (2, 0)
_HFIELD_BITS = (0, 1)
_TILE_BITS = (0, 2)
_SOLID_BITS = (0, 3)
#: Cap on the default contact patch's half extents [m] (a 4 mm grid of at most ~1000² cells).
MAX_PATCH_HALF_SIZE_M = 2.0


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


def find_id(model: mujoco.MjModel, obj: mujoco.mjtObj, name: str) -> int:
    """Id of a named model object (joint, body, site, geom …).

    Raises:
        PhysicsError: The model has no such object.
    """
    i = int(mujoco.mj_name2id(model, obj, name))
    if i < 0:
        raise PhysicsError(f"the robot MJCF has no {obj.name[6:].lower()} named {name!r}")
    return i


def _mesh_to_spec(spec: mujoco.MjSpec, name: str, mesh: trimesh.Trimesh) -> None:
    spec.add_mesh(
        name=name,
        uservert=np.asarray(mesh.vertices, dtype=np.float64).ravel().tolist(),
        userface=np.asarray(mesh.faces, dtype=np.int32).ravel().tolist(),
    )


def _add_face_proxies(
    spec: mujoco.MjSpec, robot_model: mujoco.MjModel, tool: ToolCalibration, params: ContactParams
) -> list[str]:
    """Spheres whose lowest points span the probe face's contact plane; returns their names."""
    m = robot_model
    g = find_id(m, mujoco.mjtObj.mjOBJ_GEOM, "probe_face")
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
    tcp = find_id(m, mujoco.mjtObj.mjOBJ_SITE, "tcp")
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
    """Robot MJCF + part + obstacles as one spec (see :func:`sim.physics.build_physics`).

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
        gm.contype, gm.conaffinity = ROBOT_BITS if params.robot_collisions else (0, 0)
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
        if patch is None:
            # the whole surface the tcp can reach: a plan may go wherever the arm reaches
            origin, reach = tcp_reach(UR10E, tool)
            patch = auto_patch(
                mesh_base, reach_m=reach, max_half_size=MAX_PATCH_HALF_SIZE_M, origin_base=origin
            )
        hf = heightfield_from_mesh(mesh_base, patch)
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


__all__ = ["ROBOT_BITS", "ContactParams", "FrictionFn", "compose_spec", "find_id"]
