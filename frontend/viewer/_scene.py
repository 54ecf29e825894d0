"""What the 3D scene shows of the cell: robot (live and ghost), part, obstacles, captures.

Everything is drawn in the robot base frame of the chosen station (the robot stands at
the origin). The static scene geometry (part mesh, obstacles) has no REST route, so the
cell the page was started with provides it (``backend.hardware.CellProvider.geometry``) for
display only; every action and every measured datum (captures, plans, scans, twins) comes
over the API.
"""

from __future__ import annotations

import io
from typing import TYPE_CHECKING, Any

import numpy as np
import viser
from numpy.typing import ArrayLike, NDArray

from backend.core.transforms import quat_wxyz_from_matrix

if TYPE_CHECKING:
    from backend.hardware import SceneGeometry

HOME_Q = np.array([0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0])
"""A neutral UR10e configuration [rad] shown before any capture or scan."""

PART_COLOUR = (214, 200, 170)
OBSTACLE_COLOUR = (120, 126, 140)


def load_urdf() -> Any:
    """The UR10e + tool URDF (``backend.robot.urdf_string``) as a ``yourdfpy.URDF``."""
    import yourdfpy

    from backend.robot import urdf_string

    return yourdfpy.URDF.load(io.StringIO(urdf_string()), build_scene_graph=True, load_meshes=False)


class RobotView:
    """A URDF robot in the scene that follows joint states.

    Args:
        server: The viser server.
        urdf: Parsed URDF (:func:`load_urdf`).
        root: Scene node name of the robot base.
        colour: RGBA override (a ghost), or None for the URDF's materials.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        urdf: Any,
        *,
        root: str,
        colour: tuple[float, float, float, float] | None = None,
    ) -> None:
        from viser.extras import ViserUrdf

        self.frame = server.scene.add_frame(root, show_axes=False)
        self._urdf = ViserUrdf(server, urdf, root_node_name=root, mesh_color_override=colour)
        self.q = HOME_Q.copy()
        self.set_q(self.q)

    def set_q(self, q: ArrayLike) -> None:
        """Joint positions (6,) [rad] in the order of ``backend.robot.JOINT_NAMES``."""
        self.q = np.asarray(q, dtype=np.float64).reshape(6)
        self._urdf.update_cfg(self.q)

    @property
    def visible(self) -> bool:
        return bool(self.frame.visible)

    @visible.setter
    def visible(self, value: bool) -> None:
        self.frame.visible = value


def reset_group(server: viser.ViserServer, name: str) -> None:
    """Remove the node ``name`` with everything under it and put back an empty frame."""
    server.scene.remove_by_name(name)
    server.scene.add_frame(name, show_axes=False)


def show_world(server: viser.ViserServer, geometry: SceneGeometry | None) -> dict[str, Any]:
    """Draw a station's part and obstacles (the cell's ``geometry``, in its base frame).

    Args:
        server: The viser server.
        geometry: What the cell gives for the scene and station; None draws nothing (a page
            started without a cell).

    Returns:
        ``{"part_faces": int, "obstacles": [names]}`` for the status line.
    """
    reset_group(server, "/world")
    if geometry is None:
        return {"part_faces": 0, "obstacles": []}
    part = geometry.part
    server.scene.add_mesh_simple(
        "/world/part",
        vertices=np.asarray(part.vertices, dtype=np.float32),
        faces=np.asarray(part.faces, dtype=np.uint32),
        color=PART_COLOUR,
        side="double",
        cast_shadow=False,
        receive_shadow=False,
    )
    names = []
    for i, o in enumerate(geometry.obstacles):
        server.scene.add_mesh_simple(
            f"/world/obstacles/{i}_{o.name}",
            vertices=np.asarray(o.vertices, dtype=np.float32),
            faces=np.asarray(o.faces, dtype=np.uint32),
            color=OBSTACLE_COLOUR,
            opacity=0.35 if o.name == "floor" else 1.0,
            cast_shadow=False,
            receive_shadow=False,
        )
        names.append(o.name)
    return {"part_faces": len(part.faces), "obstacles": names}


def pose_kwargs(T: ArrayLike) -> dict[str, Any]:
    """``wxyz`` and ``position`` keyword arguments of a (4, 4) pose."""
    Tm = np.asarray(T, dtype=np.float64)
    return {"wxyz": quat_wxyz_from_matrix(Tm[:3, :3]), "position": Tm[:3, 3].copy()}


def polyline_segments(points: ArrayLike) -> NDArray[np.float32]:
    """Segments (N-1, 2, 3) joining consecutive points (N, 3)."""
    p = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    if len(p) < 2:
        return np.zeros((0, 2, 3), dtype=np.float32)
    return np.ascontiguousarray(np.stack([p[:-1], p[1:]], axis=1))


def closed_segments(points: ArrayLike) -> NDArray[np.float32]:
    """Segments (N, 2, 3) of the closed polygon through points (N, 3)."""
    p = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    return np.ascontiguousarray(np.stack([p, np.roll(p, -1, axis=0)], axis=1))
