"""The page's *Display* panel: how much of the cloud and the twin is sent to the browser.

By default the capture cloud and the twin are drawn within a budget (:mod:`._lod`) and
the scene is lit without the environment map and shadows, which together keep a software
renderer interactive. *Full resolution* sends everything, *Shadows and reflections* turns
viser's default lighting back on: for an operator whose browser has a GPU. What the page
computes with (picking, A-scans, exports) is always the full-resolution data.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import trimesh
from numpy.typing import NDArray

from ._lod import DisplayMesh, decimate_mesh, subsample_cloud

if TYPE_CHECKING:
    import viser

    from ._context import DisplayContext

CLOUD_BUDGET = 100_000
"""Default most cloud points drawn: a 1280 × 720 capture has ~870k. Points are what costs
most under software rendering (orbiting with a 50k-triangle twin, one page, quiet machine:
200k points 5.2 frames/s, 100k 8.6, 50k 10.3); 100k still spaces them ~2.5 mm over a
1 × 0.6 m view."""

MESH_BUDGET = 50_000
"""Default most twin triangles drawn."""

FILL_LIGHT_INTENSITY = 0.9
"""Ambient light standing in for the environment map's: without it back faces are black."""

CLOUD_POINT_SIZE_M = 0.002
"""Drawn point size [m] (about the full cloud's spacing at the capture distance)."""


class DisplayDetail:
    """GUI folder *Display* and the drawing of the cloud and the twin within its budgets.

    Args:
        ctx: The page: its server, its worker thread and whether the cloud is shown now.
    """

    def __init__(self, ctx: DisplayContext) -> None:
        self.ctx = ctx
        gui = ctx.server.gui
        with gui.add_folder("Display"):
            self.full_res = gui.add_checkbox(
                "Full resolution",
                initial_value=False,
                hint="Send the whole cloud and twin (needs a GPU in the browser).",
            )
            self.lighting = gui.add_checkbox(
                "Shadows and reflections",
                initial_value=False,
                hint="Environment map and shadows: costly without a GPU.",
            )
            with gui.add_folder("Budget", expand_by_default=False):
                self.max_points = gui.add_number(
                    "Max points [k]", initial_value=CLOUD_BUDGET // 1000, min=10, max=2000, step=10
                )
                self.max_faces = gui.add_number(
                    "Max triangles [k]", initial_value=MESH_BUDGET // 1000, min=5, max=1000, step=5
                )
            self.info_md = gui.add_markdown("**Shown:** nothing loaded yet.")
        self._cloud: tuple[NDArray[np.float32], NDArray[np.uint8]] | None = None
        self._cloud_text = ""
        self._mesh_text = ""
        self._mesh_cache: tuple[trimesh.Trimesh, int | None, DisplayMesh] | None = None
        self.on_redraw_twin: Callable[[], None] | None = None
        """Draws the twin again (set by the page to the Twin panel's redraw)."""
        self.cloud_handle: viser.PointCloudHandle | None = None
        self.cloud_shown = 0
        self.mesh_shown = 0
        self._fill = ctx.server.scene.add_light_ambient(
            "/fill_light", intensity=FILL_LIGHT_INTENSITY
        )
        self.configure_lighting()
        for control in (self.full_res, self.max_points, self.max_faces):
            control.on_update(lambda e: ctx.run_action("display", self.redraw, e))
        self.lighting.on_update(lambda _: self.configure_lighting())

    # Budgets ---------------------------------------------------------------------------

    @property
    def cloud_budget(self) -> int | None:
        return None if self.full_res.value else int(self.max_points.value) * 1000

    @property
    def mesh_budget(self) -> int | None:
        return None if self.full_res.value else int(self.max_faces.value) * 1000

    def configure_lighting(self) -> None:
        """Cheap lighting (ambient and two lights, no shadows, no image-based light) unless ticked."""
        scene = self.ctx.server.scene
        rich = bool(self.lighting.value)
        self._fill.visible = not rich
        scene.configure_environment_map("warehouse" if rich else None)
        scene.configure_default_lights(True, cast_shadow=rich)

    # Drawing ---------------------------------------------------------------------------

    def show_cloud(
        self, points: NDArray[np.float32], colours: NDArray[np.uint8], *, visible: bool
    ) -> viser.PointCloudHandle:
        """Draw a capture cloud (N, 3) with colours (N, 3) within the point budget."""
        self._cloud = (points, colours)
        keep = subsample_cloud(points, max_points=self.cloud_budget)
        handle = self.ctx.server.scene.add_point_cloud(
            "/capture/cloud",
            np.ascontiguousarray(points[keep]),
            np.ascontiguousarray(colours[keep]),
            point_size=CLOUD_POINT_SIZE_M,
            precision="float32",
            visible=visible,
        )
        self.cloud_handle = handle
        self.cloud_shown = len(keep)
        self._cloud_text = f"cloud {len(points):,} points, {_showing(len(keep), len(points))}"
        self._update_info()
        return handle

    def set_cloud_visible(self, visible: bool) -> None:
        """Show or hide the drawn cloud (no-op without one)."""
        if self.cloud_handle is not None:
            self.cloud_handle.visible = visible

    def clear_cloud(self) -> None:
        self._cloud = None
        self.cloud_handle = None
        self._cloud_text = ""
        self._update_info()

    def display_mesh(self, mesh: trimesh.Trimesh) -> DisplayMesh:
        """The display version of ``mesh`` within the triangle budget (cached per mesh)."""
        budget = self.mesh_budget
        cached = self._mesh_cache
        # Keyed on the mesh object itself (held), so a new mesh can never reuse a stale entry.
        if cached is not None and cached[0] is mesh and cached[1] == budget:
            return cached[2]
        dm = decimate_mesh(mesh.vertices, mesh.faces, max_faces=budget)
        self._mesh_cache = (mesh, budget, dm)
        return dm

    def show_mesh(
        self, name: str, mesh: trimesh.Trimesh, vertex_colours: NDArray[np.uint8]
    ) -> viser.GlbHandle:
        """Draw ``mesh`` with per-vertex colours (V, 3) of its full resolution, within budget."""
        dm = self.display_mesh(mesh)
        shown = trimesh.Trimesh(dm.vertices, dm.faces, process=False)
        shown.visual = trimesh.visual.ColorVisuals(shown, vertex_colors=dm.layer(vertex_colours))
        handle = self.ctx.server.scene.add_mesh_trimesh(
            name, shown, cast_shadow=False, receive_shadow=False
        )
        self.mesh_shown = len(dm.faces)
        self._mesh_text = (
            f"twin {dm.full_faces:,} triangles, {_showing(len(dm.faces), dm.full_faces)}"
        )
        self._update_info()
        return handle

    def clear_mesh(self) -> None:
        self._mesh_cache = None
        self._mesh_text = ""
        self._update_info()

    def redraw(self) -> None:
        """Draw the cloud and the twin again after a change of budget."""
        if self._cloud is not None:
            self.show_cloud(*self._cloud, visible=self.ctx.cloud_visible)
        if self.on_redraw_twin is not None:
            self.on_redraw_twin()

    def _update_info(self) -> None:
        parts = [t for t in (self._cloud_text, self._mesh_text) if t]
        mode = "full resolution" if self.full_res.value else "display detail"
        self.info_md.content = (
            f"**Shown** ({mode}): " + " · ".join(parts)
            if parts
            else "**Shown:** nothing loaded yet."
        )


def _showing(shown: int, total: int) -> str:
    return "showing all" if shown >= total else f"showing {shown:,}"
