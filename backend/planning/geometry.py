"""Robot + tool collision geometry: primitives (capsules, boxes) and their sphere covers.

Frames: index 0–6 are the link frames of :func:`backend.robot.link_poses` (``base`` …
``wrist_3_link``), index 7 is the flange (tool bodies are given in it). Every primitive
is covered by spheres whose union contains it, so a sphere test that finds no contact
proves there is none (conservative), and an exact test on the primitive settles the rest.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from backend.core.arrays import F64, I64
from backend.robot import (
    UR10E,
    RobotDescription,
    ToolCalibration,
    collision_capsules,
    link_poses,
    tool_boxes,
)

FLANGE = 7
"""Frame index of the flange (tool bodies)."""


@dataclass(frozen=True)
class Primitive:
    """One collision body.

    Attributes:
        name: Link or tool body name.
        frame: Frame index (0–6 link frames, 7 flange).
        kind: ``"capsule"`` or ``"box"``.
        T_frame_prim: (4, 4) pose of the primitive in its frame; a capsule's segment
            runs along its z axis, centred, a box is centred on it.
        half_length: Capsule half segment length [m] (0 for boxes).
        radius: Capsule radius [m] (0 for boxes).
        half_extents: (3,) box half sizes [m] (zeros for capsules).
    """

    name: str
    frame: int
    kind: str
    T_frame_prim: F64
    half_length: float
    radius: float
    half_extents: F64

    @property
    def is_tool(self) -> bool:
        return self.frame == FLANGE


@dataclass(frozen=True)
class SphereModel:
    """Spheres covering every primitive.

    Attributes:
        primitives: The bodies.
        frame: (S,) frame index of each sphere.
        center_local: (S, 3) centre in its frame [m].
        radius: (S,) radius [m].
        inner_radius: (S,) radius of the ball about the centre inside the primitive [m].
        prim: (S,) index of the primitive each sphere covers.
        contact: (S,) True for the fine cover of tool boxes next to the tcp, used only
            when a contact patch is left out; those boxes also have a coarse cover
            (False) for every other test.
        bound_center: (P, 3) centre of each primitive's bounding sphere in its frame.
        bound_radius: (P,) radius of that bounding sphere [m].
        self_pairs: (Q, 2) primitive index pairs tested for self-collision.
    """

    primitives: tuple[Primitive, ...]
    frame: I64
    center_local: F64
    radius: F64
    inner_radius: F64
    prim: I64
    contact: NDArray[np.bool_]
    bound_center: F64
    bound_radius: F64
    self_pairs: I64

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.primitives)


def _z_to(v: F64) -> F64:
    """Rotation (3, 3) taking +z to the unit vector v."""
    z = v / np.linalg.norm(v)
    a = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(a, z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def primitives(tool: ToolCalibration, robot: RobotDescription = UR10E) -> list[Primitive]:
    """Arm capsules (``collision_capsules``) and tool boxes (probe face excluded)."""
    names = robot.link_names
    out: list[Primitive] = []
    for i, c in enumerate(collision_capsules(robot)):
        seg = c.p1 - c.p0
        L = float(np.linalg.norm(seg))
        T = np.eye(4)
        T[:3, :3] = _z_to(seg) if L > 1e-9 else np.eye(3)
        T[:3, 3] = 0.5 * (c.p0 + c.p1)
        out.append(
            Primitive(
                f"{c.link}#{i}", names.index(c.link), "capsule", T, 0.5 * L, c.radius, np.zeros(3)
            )
        )
    for b in tool_boxes(tool):
        out.append(
            Primitive(
                b.name,
                FLANGE,
                "box",
                np.asarray(b.T_flange_box),
                0.0,
                0.0,
                np.asarray(b.half_extents),
            )
        )
    return out


def _capsule_spheres(p: Primitive, spacing_factor: float) -> tuple[F64, F64, F64]:
    r, h = p.radius, p.half_length
    n = max(int(np.ceil(2 * h / (spacing_factor * r))), 1) + 1 if h > 0 else 1
    z = np.linspace(-h, h, n)
    s = (2 * h / (n - 1)) if n > 1 else 0.0
    R = np.sqrt(r * r + (0.5 * s) ** 2)  # covers the capsule between neighbouring centres
    c = np.zeros((n, 3))
    c[:, 2] = z
    return c, np.full(n, R), np.full(n, r)


def _box_spheres(p: Primitive, cell_m: float) -> tuple[F64, F64, F64]:
    he = p.half_extents
    n = np.maximum(np.ceil(2 * he / cell_m).astype(int), 1)
    cell = 2 * he / n
    axes = [np.linspace(-he[k] + cell[k] / 2, he[k] - cell[k] / 2, n[k]) for k in range(3)]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    # The sphere circumscribing each cell: the union covers the box.
    inner = np.min(he - np.abs(g), axis=1)  # largest ball about the centre inside the box
    return g, np.full(g.shape[0], 0.5 * float(np.linalg.norm(cell))), inner


def build_sphere_model(
    tool: ToolCalibration,
    robot: RobotDescription = UR10E,
    *,
    capsule_spacing: float = 0.75,
    box_cell_m: float = 0.02,
    contact_cell_m: float = 0.006,
    contact_near_m: float = 0.05,
    min_link_separation: int = 3,
) -> SphereModel:
    """Cover the arm and tool by spheres.

    Args:
        tool: Tool calibration (its bodies and probe body; the face is excluded).
        robot: Arm description.
        capsule_spacing: Sphere spacing along a capsule in units of its radius; the
            covering radius grows by the factor ``sqrt(1 + spacing²/4)``.
        box_cell_m: Largest cell edge of a box's cover [m].
        contact_cell_m: Cell edge for tool boxes whose centre lies within
            ``contact_near_m`` of the tcp (the probe body next to the contact patch):
            small spheres there let the patch test settle without exact distances.
        contact_near_m: See ``contact_cell_m`` [m].
        min_link_separation: Self-collision is tested between bodies whose frames are at
            least this many links apart (neighbours overlap at the joints by design).
    """
    prims = primitives(tool, robot)
    tcp = np.asarray(tool.T_flange_tcp)[:3, 3]
    frames, centres, radii, inner, owner = [], [], [], [], []
    bc, br = [], []
    fine = []
    for k, p in enumerate(prims):
        covers = [(False, box_cell_m)]
        near_tcp = np.linalg.norm(p.T_frame_prim[:3, 3] - tcp) <= contact_near_m
        if p.kind == "box" and p.is_tool and near_tcp:
            covers.append((True, contact_cell_m))
        for is_fine, cell in covers:
            c, r, ri = (
                _capsule_spheres(p, capsule_spacing)
                if p.kind == "capsule"
                else _box_spheres(p, cell)
            )
            c_frame = c @ p.T_frame_prim[:3, :3].T + p.T_frame_prim[:3, 3]
            frames.append(np.full(len(r), p.frame))
            centres.append(c_frame)
            radii.append(r)
            inner.append(ri)
            owner.append(np.full(len(r), k))
            fine.append(np.full(len(r), is_fine))
            if not is_fine:
                bc.append(p.T_frame_prim[:3, 3])
                br.append(
                    float(np.max(np.linalg.norm(c_frame - p.T_frame_prim[:3, 3], axis=1) + r))
                )
    pairs = [
        (i, j)
        for i in range(len(prims))
        for j in range(i + 1, len(prims))
        if abs(prims[i].frame - prims[j].frame) >= min_link_separation
    ]
    return SphereModel(
        primitives=tuple(prims),
        frame=np.concatenate(frames).astype(np.int64),
        center_local=np.concatenate(centres),
        radius=np.concatenate(radii),
        inner_radius=np.concatenate(inner),
        prim=np.concatenate(owner).astype(np.int64),
        contact=np.concatenate(fine).astype(bool),
        bound_center=np.array(bc),
        bound_radius=np.array(br),
        self_pairs=np.array(pairs, dtype=np.int64).reshape(-1, 2),
    )


def frame_poses(q: F64, robot: RobotDescription = UR10E) -> F64:
    """(N, 8, 4, 4) poses of the 7 link frames and the flange for configurations (N, 6)."""
    L = link_poses(q, robot)
    out = np.empty((L.shape[0], 8, 4, 4))
    out[:, :7] = L
    out[:, 7] = L[:, 6] @ robot.link_to_dh(5)
    return out


def frames_fast(q: F64, robot: RobotDescription = UR10E) -> F64:
    """(8, N, 3, 4) ``[R | t]`` of the 7 link frames and the flange for configurations (N, 6).

    Same poses as :func:`frame_poses` (frame-major, the bottom row dropped), built with
    elementwise rotations about z and one (3N × 4)·(4 × 4) product per joint instead of
    batched 4 × 4 products.
    """
    qb = np.asarray(q, dtype=np.float64).reshape(-1, 6)
    n = qb.shape[0]
    out = np.empty((8, n, 3, 4))
    out[0] = np.eye(4)[:3]
    F = np.broadcast_to(np.eye(4)[:3], (n, 3, 4))  # DH frame F_{i-1}
    c, s = np.cos(qb), np.sin(qb)
    for i in range(6):
        # L_i = F_{i-1} · Tz(d_i) Rz(θ_i); F_i = L_i · Tx(a_i) Rx(α_i)
        L = out[i + 1]
        ci, si = c[:, i, None], s[:, i, None]
        L[:, :, 0] = ci * F[:, :, 0] + si * F[:, :, 1]
        L[:, :, 1] = ci * F[:, :, 1] - si * F[:, :, 0]
        L[:, :, 2] = F[:, :, 2]
        L[:, :, 3] = F[:, :, 3] + robot.d[i] * F[:, :, 2]
        F = (L.reshape(-1, 4) @ robot.link_to_dh(i)).reshape(n, 3, 4)
    out[7] = F
    return out


def points_in_frame(T: F64, local: F64) -> F64:
    """World positions (N, K, 3) of points (K, 3) fixed in one frame posed by T (N, 3, 4)."""
    n = T.shape[0]
    Xh = np.empty((4, local.shape[0]))
    Xh[:3] = local.T
    Xh[3] = 1.0
    return np.ascontiguousarray(np.swapaxes((T.reshape(-1, 4) @ Xh).reshape(n, 3, -1), 1, 2))


def transform_local(T: F64, frame: I64, local: F64) -> F64:
    """World positions (N, S, 3) of points (S, 3) fixed in frames ``frame`` (S,) of poses T (N, F, 4, 4)."""
    out = np.empty((T.shape[0], frame.shape[0], 3))
    for f in np.unique(frame):
        sel = frame == f
        # (N, 3, 3) @ (3, k) -> (N, 3, k): one matmul per frame instead of a gather per point
        out[:, sel] = np.swapaxes(T[:, f, :3, :3] @ local[sel].T, 1, 2) + T[:, f, None, :3, 3]
    return out


def point_primitive_distance(p: Primitive, T_base_frame: F64, points: F64) -> F64:
    """Exact distance (M,) [m] from points (M, 3) to a primitive posed by its frame (4, 4).

    Negative inside a capsule (distance to the axis minus radius); zero inside a box.
    """
    T = T_base_frame @ p.T_frame_prim
    local = (points - T[:3, 3]) @ T[:3, :3]
    if p.kind == "capsule":
        z = np.clip(local[:, 2], -p.half_length, p.half_length)
        d = local.copy()
        d[:, 2] -= z
        return np.asarray(np.linalg.norm(d, axis=1) - p.radius)
    excess = np.maximum(np.abs(local) - p.half_extents, 0.0)
    return np.asarray(np.linalg.norm(excess, axis=1))


def ball_outside_ball(c: F64, r: F64, w: F64, rho: float) -> tuple[F64, F64, NDArray[np.bool_]]:
    """A ball containing the part of the balls B(c, r) outside the ball B(w, ρ).

    The part of B(c, r) outside B(w, ρ) lies in the cap of B(c, r) beyond the plane of the
    two spheres' intersection circle; when that plane lies beyond c (seen from w) the cap
    is inside the ball about the circle's centre with the circle's radius, which is
    smaller than r and farther from w. Otherwise B(c, r) itself is returned.

    Args:
        c: (K, 3) ball centres [m].
        r: (K,) ball radii [m].
        w: (K, 3) centres of the excluded ball [m].
        rho: Radius of the excluded ball [m].

    Returns:
        ``(centre (K, 3), radius (K,), empty (K,))``: the covering ball, and True where
        B(c, r) lies inside B(w, ρ) (nothing outside it).
    """
    v = c - w
    a = np.sqrt(np.einsum("ij,ij->i", v, v))
    a_ = np.maximum(a, 1e-12)
    x0 = (a * a + rho * rho - r * r) / (2.0 * a_)  # plane of the intersection circle
    h2 = rho * rho - x0 * x0
    cap = (x0 >= a) & (h2 > 0) & (a > 1e-9)
    centre = np.where(cap[:, None], w + (x0 / a_)[:, None] * v, c)
    rad = np.where(cap, np.sqrt(np.maximum(h2, 0.0)), r)
    return centre, rad, np.asarray(a + r <= rho)


def point_segment_distance(p: F64, a: F64, b: F64) -> F64:
    """Distances (N,) from points p (N, 3) to segments a–b (N, 3)."""
    ab = b - a
    t = np.clip(
        np.einsum("ni,ni->n", p - a, ab) / np.maximum(np.einsum("ni,ni->n", ab, ab), 1e-18), 0, 1
    )
    return np.asarray(np.linalg.norm(p - (a + t[:, None] * ab), axis=1))


def segment_distance(p0: F64, p1: F64, q0: F64, q1: F64) -> F64:
    """Smallest distances (N,) between segments p0–p1 and q0–q1 (each (N, 3)).

    Closest points of the two lines clamped to the segments (Ericson, Real-Time
    Collision Detection, 5.1.9), vectorised.
    """
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a = np.einsum("ni,ni->n", d1, d1)
    e = np.einsum("ni,ni->n", d2, d2)
    f = np.einsum("ni,ni->n", d2, r)
    c = np.einsum("ni,ni->n", d1, r)
    b = np.einsum("ni,ni->n", d1, d2)
    eps = 1e-18
    denom = a * e - b * b
    s = np.where(denom > eps, np.clip((b * f - c * e) / np.maximum(denom, eps), 0, 1), 0.0)
    t = np.where(e > eps, (b * s + f) / np.maximum(e, eps), 0.0)
    # t outside [0, 1]: clamp it and recompute s
    t_c = np.clip(t, 0, 1)
    s = np.where(
        t != t_c, np.where(a > eps, np.clip((t_c * b - c) / np.maximum(a, eps), 0, 1), 0.0), s
    )
    t = t_c
    return np.asarray(np.linalg.norm((p0 + s[:, None] * d1) - (q0 + t[:, None] * d2), axis=1))
