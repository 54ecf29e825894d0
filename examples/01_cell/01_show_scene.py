"""Show a simulated scene in viser: robot, part with its QR codes, obstacles, a capture.

Takes a capture at a station (the camera pose the robot reaches), then shows everything in
the station's base frame: the UR10e at that configuration (viser's URDF loader on
``backend.robot.urdf_string()``, or its link frames if that fails), the part mesh coloured by
``albedo_at`` (QR codes included), the obstacles, the camera frustum with the colour image
and the captured point cloud (float32 positions).

Run::

    .venv/bin/python examples/01_cell/01_show_scene.py --scene hull_section --station 1

and open http://localhost:8080. ``--seconds N`` serves for N seconds and exits (for tests).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="hull_section")
    parser.add_argument("--station", default="0")
    parser.add_argument("--port", type=int, default=8080)
    parser.add_argument("--seconds", type=float, default=None, help="Exit after this long.")
    args = parser.parse_args(argv)

    import viser

    from backend.core.transforms import quat_wxyz_from_matrix, transform_points
    from backend.robot import link_poses, urdf_string
    from sim.capture import capture_station
    from sim.scene import load_scene
    from sim.world import build_world

    world = build_world(load_scene(args.scene))
    k = world.scene.station_index(args.station)
    cap = capture_station(world, k)
    T_base_cell = world.T_base_cell(k)

    server = viser.ViserServer(port=args.port)
    server.scene.add_frame("/base", axes_length=0.2, axes_radius=0.008)

    # Robot.
    try:
        import yourdfpy
        from viser.extras import ViserUrdf

        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "ur10e.urdf"
            path.write_text(urdf_string())
            urdf = ViserUrdf(server, yourdfpy.URDF.load(str(path)), root_node_name="/robot")
        urdf.update_cfg(cap.joint_positions)
    except Exception as exc:  # the loader is optional: fall back to the link frames
        print(f"URDF view unavailable ({exc}); showing link frames")
        for i, T in enumerate(link_poses(cap.joint_positions)[0]):
            server.scene.add_frame(
                f"/robot/link_{i}",
                wxyz=quat_wxyz_from_matrix(T[:3, :3]),
                position=T[:3, 3],
                axes_length=0.1,
                axes_radius=0.005,
            )

    # Part, coloured by its albedo (paint + QR modules) at the vertices.
    part = world.part
    mesh = part.mesh.copy()
    colours = (255 * part.albedo_at(mesh.vertices)).astype(np.uint8)
    mesh.apply_transform(T_base_cell @ world.T_cell_part)
    mesh.visual.vertex_colors = np.column_stack([colours, np.full(len(colours), 255, np.uint8)])
    server.scene.add_mesh_trimesh("/part", mesh)
    # QR codes are finer than the mesh: show their texture as dense coloured points.
    for i, m in enumerate(part.markers):
        n = 120
        a, b = np.meshgrid(np.linspace(-0.5, 0.5, n), np.linspace(-0.5, 0.5, n))
        pts = part.lift(m.T_part_marker, m.size_m * np.column_stack([a.ravel(), b.ravel()]))
        pts_off = pts + 0.001 * part.normals(part.uv_of(pts))
        col = (255 * part.albedo_at(pts)).astype(np.uint8)
        server.scene.add_point_cloud(
            f"/markers/{i}",
            transform_points(T_base_cell @ world.T_cell_part, pts_off).astype(np.float32),
            col,
            point_size=m.size_m / n * 1.2,
            precision="float32",
        )

    for o in world.obstacles:
        om = o.mesh.copy()
        om.apply_transform(T_base_cell)
        grey = int(255 * o.albedo)
        server.scene.add_mesh_simple(
            f"/obstacles/{o.name}",
            vertices=om.vertices.astype(np.float32),
            faces=om.faces.astype(np.uint32),
            color=(grey, grey, grey),
        )

    # Camera frustum with the image, and the captured cloud in the base frame.
    K = cap.K
    fov = 2 * np.arctan(0.5 * cap.height / K[1, 1])
    server.scene.add_camera_frustum(
        "/camera",
        fov=float(fov),
        aspect=cap.width / cap.height,
        scale=0.12,
        image=cap.rgb[::4, ::4],
        wxyz=quat_wxyz_from_matrix(cap.T_base_camera[:3, :3]),
        position=cap.T_base_camera[:3, 3],
    )
    v, u = np.nonzero(cap.depth_m > 0)
    z = cap.depth_m[v, u].astype(np.float64)
    p_cam = np.column_stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z])
    step = max(1, len(z) // 200_000)
    p_base = transform_points(cap.T_base_camera, p_cam[::step])
    server.scene.add_point_cloud(
        "/capture",
        p_base.astype(np.float32),
        cap.rgb[v, u][::step],
        point_size=0.002,
        precision="float32",
    )
    print(f"viser running on http://localhost:{args.port} (scene {args.scene}, station {k})")
    t_end = None if args.seconds is None else time.monotonic() + args.seconds
    try:
        while t_end is None or time.monotonic() < t_end:
            time.sleep(0.1)
    finally:
        server.stop()


if __name__ == "__main__":
    main()
