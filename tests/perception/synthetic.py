"""Synthetic RGB-D captures for perception/planning tests (no simulator needed).

A Wigley-like hull patch standing in front of the robot, optional port holes, a floor
and a support post, ray cast with Open3D and given the D415 depth noise of SPEC §4
(σ_z = Z²·s/(f·B)), 100 µm depth quantisation and dropped grazing pixels.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import open3d as o3d
from numpy.typing import NDArray

from backend.core.transforms import look_at

F64 = NDArray[np.float64]
FX_D415 = 1004.6
BASELINE_M = 0.055
SUBPIXEL = 0.08


def sigma_z(z: F64 | float, f: float = FX_D415) -> F64:
    """D415 depth RMS error [m] at depth z [m] (SPEC §4)."""
    return np.asarray(z) ** 2 * SUBPIXEL / (f * BASELINE_M)


def grid_mesh(fn, a: F64, b: F64, keep=None) -> o3d.t.geometry.TriangleMesh:  # type: ignore[no-untyped-def]
    """Triangle mesh of the parametric surface fn(A, B) -> (..., 3) on grid a × b."""
    A, B = np.meshgrid(a, b, indexing="ij")
    V = fn(A, B).reshape(-1, 3)
    na, nb = A.shape
    i, j = np.meshgrid(np.arange(na - 1), np.arange(nb - 1), indexing="ij")
    v00 = (i * nb + j).ravel()
    v10, v01, v11 = v00 + nb, v00 + 1, v00 + nb + 1
    F = np.concatenate([np.stack([v00, v10, v11], 1), np.stack([v00, v11, v01], 1)])
    if keep is not None:
        c = V[F].mean(axis=1)
        F = F[keep(c)]
    m = o3d.t.geometry.TriangleMesh()
    m.vertex.positions = o3d.core.Tensor(V.astype(np.float32))
    m.triangle.indices = o3d.core.Tensor(F.astype(np.int32))
    return m


@dataclass
class HullScene:
    """A hull patch in the robot base frame: surface x = x0 − bulge(y, z)."""

    x0: float = 1.35
    beam: float = 0.5
    length: float = 4.0
    draft: float = 1.6
    z_mid: float = 0.35
    holes: list[tuple[float, float, float]] = field(default_factory=list)  # (y, z, radius)
    post: tuple[float, float, float, float] | None = None  # (x, y, half width, height)

    def surface(self, y: F64, z: F64) -> F64:
        bulge = (
            self.beam
            / 2
            * (1 - (2 * y / self.length) ** 2)
            * (1 - ((z - self.z_mid) / self.draft) ** 2)
        )
        return np.stack([self.x0 - bulge, y, z], axis=-1)

    def _not_hole(self, c: F64) -> NDArray[np.bool_]:
        ok = np.ones(c.shape[0], bool)
        for y, z, r in self.holes:
            ok &= (c[:, 1] - y) ** 2 + (c[:, 2] - z) ** 2 > r * r
        return ok

    def part_mesh(self) -> o3d.t.geometry.TriangleMesh:
        a = np.linspace(-1.2, 1.2, 481)
        b = np.linspace(-0.35, 1.05, 281)
        return grid_mesh(self.surface, a, b, keep=self._not_hole)

    def other_meshes(self) -> list[o3d.t.geometry.TriangleMesh]:
        out = []
        floor = o3d.t.geometry.TriangleMesh.create_box(6.0, 6.0, 0.01)
        floor.translate([-1.0, -3.0, -0.40])
        out.append(floor)
        wall = o3d.t.geometry.TriangleMesh.create_box(0.01, 6.0, 3.0)
        wall.translate([2.6, -3.0, -0.4])
        out.append(wall)
        if self.post is not None:
            x, y, h, top = self.post
            box = o3d.t.geometry.TriangleMesh.create_box(2 * h, 2 * h, top + 0.4)
            box.translate([x - h, y - h, -0.4])
            out.append(box)
        return out


@dataclass
class SyntheticCapture:
    depth_m: NDArray[np.float32]
    true_depth_m: NDArray[np.float32]
    part_hit: NDArray[np.bool_]
    K: F64
    T_base_camera: F64
    scene: HullScene
    meshes: list[tuple[F64, NDArray[np.int32]]]
    visible: list[NDArray[np.int64]]

    def visible_meshes(self) -> list[tuple[F64, NDArray[np.int32]]]:
        """Triangles of every scene mesh that at least one pixel ray hit (what the camera saw)."""
        return [
            (V, F[vis]) for (V, F), vis in zip(self.meshes, self.visible, strict=True) if vis.size
        ]


def intrinsics(width: int = 1280, height: int = 720) -> F64:
    f = FX_D415 * width / 1280
    return np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1.0]])


def render(
    scene: HullScene,
    eye: tuple[float, float, float] = (0.15, 0.0, 0.45),
    target: tuple[float, float, float] = (1.0, 0.0, 0.35),
    *,
    width: int = 1280,
    height: int = 720,
    seed: int = 0,
    noise: bool = True,
    grazing_drop_deg: float = 80.0,
) -> SyntheticCapture:
    """Ray cast the scene from a camera at ``eye`` looking at ``target`` (base frame)."""
    T = look_at(np.array(eye), np.array(target))
    return render_pose(
        scene,
        T,
        width=width,
        height=height,
        seed=seed,
        noise=noise,
        grazing_drop_deg=grazing_drop_deg,
    )


def render_pose(
    scene: HullScene,
    T: F64,
    *,
    width: int = 1280,
    height: int = 720,
    seed: int = 0,
    noise: bool = True,
    grazing_drop_deg: float = 80.0,
) -> SyntheticCapture:
    """Ray cast the scene from the optical camera pose T (4, 4) in the base frame."""
    rs = o3d.t.geometry.RaycastingScene()
    all_meshes = [scene.part_mesh(), *scene.other_meshes()]
    ids = [rs.add_triangles(m) for m in all_meshes]
    part_id = ids[0]
    K = intrinsics(width, height)
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    d_cam = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u, float)], -1)
    d_base = d_cam @ T[:3, :3].T
    rays = np.concatenate([np.broadcast_to(T[:3, 3], d_base.shape), d_base], -1).astype(np.float32)
    ans = rs.cast_rays(o3d.core.Tensor(rays))
    Z = ans["t_hit"].numpy().astype(np.float64)
    geom = ans["geometry_ids"].numpy()
    prim = ans["primitive_ids"].numpy()
    visible = [np.unique(prim[geom == g]).astype(np.int64) for g in ids]
    meshes = [
        (m.vertex.positions.numpy().astype(np.float64), m.triangle.indices.numpy().astype(np.int32))
        for m in all_meshes
    ]
    nrm = ans["primitive_normals"].numpy().astype(np.float64)
    Z[~np.isfinite(Z)] = 0.0
    true = Z.copy()
    dn = d_base / np.linalg.norm(d_base, axis=-1, keepdims=True)
    cosang = np.abs(np.einsum("hwk,hwk->hw", dn, nrm))
    drop = cosang < np.cos(np.radians(grazing_drop_deg))
    if noise:
        rng = np.random.default_rng(seed)
        Z = Z + rng.normal(0.0, 1.0, Z.shape) * sigma_z(Z, K[0, 0])
        Z = np.round(Z / 1e-4) * 1e-4
    Z[drop | (true <= 0)] = 0.0
    return SyntheticCapture(
        depth_m=Z.astype(np.float32),
        true_depth_m=true.astype(np.float32),
        part_hit=(geom == part_id) & (Z > 0),
        K=K,
        T_base_camera=T,
        scene=scene,
        meshes=meshes,
        visible=visible,
    )


def distance_to_part(scene: HullScene, points: F64) -> F64:
    """Unsigned distance (M,) [m] from points to the true part surface."""
    rs = o3d.t.geometry.RaycastingScene()
    rs.add_triangles(scene.part_mesh())
    return (
        rs.compute_distance(o3d.core.Tensor(np.asarray(points, np.float32))).numpy().astype(float)
    )


def robot_capture(
    scene: HullScene,
    eye: tuple[float, float, float] = (0.50, 0.0, 0.45),
    target: tuple[float, float, float] = (1.0, 0.0, 0.35),
    *,
    seed: int = 0,
    noise: bool = True,
    width: int = 1280,
    height: int = 720,
):  # type: ignore[no-untyped-def]
    """A Capture taken by the tool camera with the robot at an IK solution for that view.

    Returns (Capture, SyntheticCapture).
    """
    from backend.core.transforms import invert_T
    from backend.hardware import CameraIntrinsics
    from backend.perception.capture import Capture
    from backend.robot import fk, ik_flange, load_tool_calibration

    cal = load_tool_calibration("cw_probe")
    T_cam = look_at(np.array(eye), np.array(target))
    T_flange = T_cam @ invert_T(cal.T_flange_camera)
    ik = ik_flange(T_flange)
    # elbow-up, wrist-down style branch closest to a typical working posture
    ref = np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0])
    qs = ik.q[0][ik.valid[0]]
    q = qs[np.argmin(np.linalg.norm(qs - ref, axis=1))]
    T_cam = fk(q)[0] @ cal.T_flange_camera
    sc = render_pose(scene, T_cam, seed=seed, noise=noise, width=width, height=height)
    rgb = np.full((height, width, 3), 128, np.uint8)
    rgb[sc.part_hit] = (200, 180, 160)
    cap = Capture(
        rgb=rgb,
        depth_m=sc.depth_m,
        intrinsics=CameraIntrinsics(width=width, height=height, K=sc.K),
        depth_scale=1e-4,
        T_base_camera=T_cam,
        T_base_flange=fk(q)[0],
        joint_positions=q,
        meta={"scene": "synthetic_hull"},
    )
    return cap, sc
