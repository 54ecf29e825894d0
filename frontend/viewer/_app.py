"""The 3D operator page: one viser server, its GUI and the capture → region → plan → scan flow.

The page holds one shared cell state (one robot, one operator at a time, any number of
watchers). Every action is a REST call; long ones run on a single worker thread so they
serialise and the GUI stays live while jobs are followed over their event streams.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import TYPE_CHECKING, Any

import numpy as np
import viser

from backend.perception import Capture

from . import _geometry as geo
from ._client import ApiClient
from ._display import DisplayDetail
from ._identity import event_session
from ._roi import RoiEditor
from ._scene import (
    RobotView,
    closed_segments,
    load_urdf,
    polyline_segments,
    pose_kwargs,
    reset_group,
    show_world,
)
from ._workflow import WorkflowPanels
from .errors import RoiEditError, ViewerError

if TYPE_CHECKING:
    from backend.hardware import CellProvider

log = logging.getLogger(__name__)

BOARD_DEPTH_M = 0.25
"""Distance of the clickable image board in front of the capture camera [m]."""


class OperatorApp:
    """GUI and scene of the operator page.

    The panels it builds see it only through the contexts of :mod:`._context`
    (:class:`~._context.WorkflowContext`, :class:`~._context.DisplayContext`).

    Args:
        server: A started viser server.
        api: Client of the hullscan API.
        cell: The cell whose static geometry the scene shows (None: none is drawn).
    """

    def __init__(
        self, server: viser.ViserServer, api: ApiClient, *, cell: CellProvider | None = None
    ) -> None:
        self.server = server
        self.api = api
        self.cell = cell
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="hullscan-viewer")
        self._lock = threading.RLock()
        self.capture: Capture | None = None
        self.capture_id: str | None = None
        self.board: geo.ImageBoard | None = None
        self.roi: RoiEditor | None = None
        self.kinds: set[str] = set()
        self.part_id: str | None = None
        self.scene_info: dict[str, dict[str, Any]] | None = None
        self.busy = False

        server.scene.set_up_direction("+z")
        server.initial_camera.position = (-1.6, -2.4, 1.9)
        server.initial_camera.look_at = (0.5, 0.3, 0.3)
        server.gui.configure_theme(control_width="large", dark_mode=False)
        server.scene.add_grid("/grid", width=6.0, height=6.0, cell_size=0.25, plane="xy")
        urdf = load_urdf()
        self.robot = RobotView(server, urdf, root="/robot")
        self.ghost = RobotView(server, urdf, root="/ghost", colour=(0.35, 0.85, 0.45, 0.35))
        self.ghost.visible = False
        self._build_gui()
        self.flow = WorkflowPanels(self)
        self.display = DisplayDetail(self)
        self.display.on_redraw_twin = self.flow.redraw_twin
        self.run_action("connect", self._connect)

    # GUI -------------------------------------------------------------------------------

    def _build_gui(self) -> None:
        gui = self.server.gui
        self.status = gui.add_markdown("**Status:** connecting to the API …")
        with gui.add_folder("1 · Cell"):
            self.scene_dd = gui.add_dropdown("Scene", options=("hull_section",))
            self.station_dd = gui.add_dropdown("Station", options=("0",))
            self.part_qr = gui.add_text("Part QR", initial_value="")
            # The page keeps the cloud of every stride-th pixel; the Display panel decides how
            # much of it reaches the browser.
            self.stride = gui.add_slider("Cloud stride", min=1, max=8, step=1, initial_value=1)
            self.capture_btn = gui.add_button("Capture", icon=viser.Icon.CAMERA)
        with gui.add_folder("2 · Region"):
            self.draw_cb = gui.add_checkbox("Draw on image", initial_value=False)
            self.close_btn = gui.add_button("Close polygon")
            with gui.add_folder("Edit", expand_by_default=True):
                self.undo_btn = gui.add_button("Undo")
                self.clear_btn = gui.add_button("Clear")
                self.whole_btn = gui.add_button("Whole image")
            self.roi_md = gui.add_markdown("No capture yet.")
            self.preview = gui.add_image(np.zeros((36, 64, 3), np.uint8), label="RGB")

        self.scene_dd.on_update(lambda e: self.run_action("scene", self._load_world, e))
        self.station_dd.on_update(lambda e: self.run_action("scene", self._load_world, e))
        self.capture_btn.on_click(lambda e: self.run_action("capture", self._capture, e))
        self.draw_cb.on_update(lambda _: self._set_draw_mode(self.draw_cb.value))
        self.close_btn.on_click(lambda _: self._edit_roi(lambda r: r.close()))
        self.undo_btn.on_click(lambda _: self._edit_roi(lambda r: r.undo()))
        self.clear_btn.on_click(lambda _: self._edit_roi(lambda r: r.clear()))
        self.whole_btn.on_click(
            lambda _: self._edit_roi(lambda r: r.add_rectangle(0, 0, r.width - 1, r.height - 1))
        )

    # What the panels read (see ._context) ---------------------------------------------

    @property
    def scene_name(self) -> str:
        return str(self.scene_dd.value)

    @property
    def station(self) -> int:
        return int(self.station_dd.value)

    @property
    def qr_payload(self) -> str:
        return str(self.part_qr.value).strip()

    @property
    def cloud_visible(self) -> bool:
        return not self.draw_cb.value

    def set_status(self, text: str, *, error: bool = False) -> None:
        prefix = "**Error:** " if error else "**Status:** "
        self.status.content = prefix + text

    def run_action(self, name: str, fn: Callable[[], None], event: Any = None) -> None:
        """Run ``fn`` on the worker thread; errors land in the status line, not a traceback.

        ``event`` is the GUI event that asked for it: its browser's operator is who the API
        calls of ``fn`` act as (see ``_identity``).
        """
        session = event_session(self.server, event)

        def wrapped() -> None:
            self.busy = True
            try:
                with self.api.acting_as(session):
                    fn()
            except ViewerError as exc:
                self.set_status(f"{name}: {exc}", error=True)
            except Exception as exc:  # a GUI must report, never die
                log.exception("viewer action %s failed", name)
                self.set_status(f"{name}: {type(exc).__name__}: {exc}", error=True)
            finally:
                self.busy = False

        self.last_action: Future[None] = self._pool.submit(wrapped)

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)

    # Actions ---------------------------------------------------------------------------

    def _connect(self) -> None:
        if not self.api.wait_ready(60.0):
            raise ViewerError(f"the API at {self.api.base_url} does not answer")
        scenes = self.api.scenes()
        self.scene_info = {s["name"]: s for s in scenes}
        self.kinds = self.api.job_kinds()
        names = tuple(self.scene_info) or ("hull_section",)
        self.scene_dd.options = names
        if "hull_section" in names:
            self.scene_dd.value = "hull_section"  # type: ignore[misc]
        self._update_stations()
        self.flow.update_availability(self.kinds)
        self._load_world()

    def _update_stations(self) -> None:
        info = self.scene_info or {}
        n = int(info.get(self.scene_dd.value, {}).get("stations", 1))
        opts = tuple(str(i) for i in range(max(n, 1)))
        if tuple(self.station_dd.options) != opts:
            self.station_dd.options = opts
        if self.station_dd.value not in opts:
            self.station_dd.value = opts[0]  # type: ignore[misc]

    def _load_world(self) -> None:
        if self.scene_info is None:  # not connected yet
            return
        self._update_stations()
        scene, station = self.scene_name, self.station
        self.set_status(f"loading scene {scene}, station {station} …")
        info = show_world(
            self.server, None if self.cell is None else self.cell.geometry(scene, station)
        )
        self._clear_capture()
        self.flow.clear()
        self.set_status(
            f"scene **{scene}**, station {station}: part {info['part_faces']} triangles, "
            f"{len(info['obstacles'])} obstacles. Press **Capture**."
        )

    def _clear_capture(self) -> None:
        with self._lock:
            self.capture = None
            self.capture_id = None
            self.board = None
            self.roi = None
        for name in ("/capture", "/roi"):
            reset_group(self.server, name)
        self.display.clear_cloud()
        self.roi_md.content = "No capture yet."

    def _capture(self) -> None:
        scene, station = self.scene_name, self.station
        self.set_status(f"capturing at station {station} …")
        self.part_id = self._lookup_part()
        job_id = self.api.simulate_capture(scene=scene, station=station, part_id=self.part_id)
        outcome = self.api.follow(job_id, self.progress_status("capture"))
        if outcome.state != "succeeded" or not outcome.result:
            raise ViewerError(f"capture job {job_id} {outcome.state}: {outcome.error}")
        capture_id = str(outcome.result["capture_id"])
        cap = self.api.capture(capture_id)
        self.show_capture(capture_id, cap)
        self.set_status(
            f"capture `{capture_id}`: {cap.intrinsics.width}×{cap.intrinsics.height}. "
            "Tick **Draw on image** and click the region's corners."
        )

    def _lookup_part(self) -> str | None:
        """The part carrying the QR payload typed in the GUI (None when empty)."""
        payload = self.qr_payload
        if not payload:
            return None
        part = self.api.get_json("/api/v1/parts/by-qr", payload=payload)
        return str(part["id"])

    def progress_status(self, what: str) -> Callable[[dict[str, Any]], None]:
        """An event handler writing ``what``'s progress events to the status line."""

        def on_event(ev: dict[str, Any]) -> None:
            if ev.get("type") in ("progress", "state") and ev.get("progress") is not None:
                stage = ev.get("stage") or ev.get("state") or ""
                self.set_status(f"{what}: {stage} ({100 * float(ev['progress']):.0f} %)")

        return on_event

    def show_capture(self, capture_id: str, cap: Capture) -> None:
        """Draw a capture: camera frustum with its image, the cloud, the clickable board."""
        w, h = cap.intrinsics.width, cap.intrinsics.height
        K = np.asarray(cap.intrinsics.K)
        board = geo.image_board(K, cap.T_base_camera, w, h, depth_m=BOARD_DEPTH_M)
        with self._lock:
            self.capture, self.capture_id, self.board = cap, capture_id, board
            self.roi = RoiEditor(w, h)
        if cap.joint_positions is not None:
            self.robot.set_q(cap.joint_positions)
        fov = 2.0 * np.arctan2(h / 2.0, K[1, 1])
        self.server.scene.add_camera_frustum(
            "/capture/frustum",
            fov=float(fov),
            aspect=w / h,
            scale=0.12,
            color=(255, 140, 0),
            image=cap.rgb[::4, ::4],
            **pose_kwargs(cap.T_base_camera),
        )
        points, colours = geo.display_cloud(
            cap.depth_m, cap.rgb, K, cap.T_base_camera, stride=int(self.stride.value)
        )
        self.display.show_cloud(points, colours, visible=self.cloud_visible)
        self.board_handle = self.server.scene.add_image(
            "/capture/board",
            cap.rgb,
            board.width_m,
            board.height_m,
            format="jpeg",
            jpeg_quality=85,
            cast_shadow=False,
            receive_shadow=False,
            visible=bool(self.draw_cb.value),
            wxyz=board.wxyz,
            position=board.position,
        )
        self.board_handle.on_click(self._on_board_click)
        self.cloud_points = int(points.shape[0])
        self._refresh_roi()
        if self.draw_cb.value:
            self._snap_cameras()

    # Region ----------------------------------------------------------------------------

    def _set_draw_mode(self, on: bool) -> None:
        if self.board is None:
            if on:
                self.set_status("take a capture first", error=True)
            return
        self.board_handle.visible = on
        # The board hides the cloud from the capture viewpoint; not drawing it keeps clicks fast.
        self.display.set_cloud_visible(not on)
        if on:
            self._snap_cameras()
            self.set_status("click the region's corners on the image, then **Close polygon**")

    def _snap_cameras(self) -> None:
        """Put every client's view at the capture camera, so the board fills the view."""
        board = self.board
        if board is None:
            return
        T = board.T_base_camera
        K = board.K
        h = board.size[1]
        fov = 2.0 * np.arctan2(h / 2.0, K[1, 1]) * 1.04
        for client in self.server.get_clients().values():
            with client.atomic():
                client.camera.up_direction = -T[:3, 1]
                client.camera.position = T[:3, 3]
                client.camera.look_at = T[:3, 3] + T[:3, 2] * 0.5
                client.camera.fov = float(fov)

    def view_overview(self, target: np.ndarray) -> None:
        """Put every client's view behind and above the robot, looking at ``target`` (3,)."""
        t = np.asarray(target, dtype=np.float64)
        eye = t + np.array([-1.2, -1.4, 1.0])
        for client in self.server.get_clients().values():
            with client.atomic():
                client.camera.up_direction = (0.0, 0.0, 1.0)
                client.camera.position = eye
                client.camera.look_at = t
                client.camera.fov = float(np.deg2rad(50.0))

    def end_drawing(self) -> None:
        """Leave region drawing: hide the board, show the cloud again."""
        if self.draw_cb.value:
            self.draw_cb.value = False  # type: ignore[misc]
        if self.board is not None:
            self.board_handle.visible = False
            self.display.set_cloud_visible(True)

    def _on_board_click(self, event: Any) -> None:
        board, roi = self.board, self.roi
        if board is None or roi is None or not self.draw_cb.value:
            return
        uv = geo.ray_to_pixel(board, event.ray_origin, event.ray_direction)
        if uv is None:
            return
        with self._lock:
            roi.add_vertex(float(uv[0]), float(uv[1]))
        self._refresh_roi(mask_changed=False)

    def _edit_roi(self, edit: Callable[[RoiEditor], Any]) -> None:
        roi = self.roi
        if roi is None:
            self.set_status("take a capture first", error=True)
            return
        try:
            with self._lock:
                edit(roi)
        except RoiEditError as exc:
            self.set_status(str(exc), error=True)
            return
        self._refresh_roi()
        if roi.polygons and not roi.current:
            self.set_status("region ready: set the raster options and press **Plan**")

    def _refresh_roi(self, *, mask_changed: bool = True) -> None:
        """Redraw polygons on the board and, when the selection changed, the masked images."""
        roi, board, cap = self.roi, self.board, self.capture
        if roi is None or board is None or cap is None:
            return
        scene = self.server.scene
        reset_group(self.server, "/roi")
        for i, poly in enumerate(roi.polygons):
            pts = geo.pixels_to_board_points(board, poly)
            scene.add_line_segments(
                f"/roi/closed_{i}", closed_segments(pts), (40, 220, 90), thickness=0.0008
            )
        if roi.current:
            pts = geo.pixels_to_board_points(board, np.asarray(roi.current))
            scene.add_point_cloud(
                "/roi/vertices",
                pts.astype(np.float32),
                (255, 220, 0),
                point_size=0.002,
                precision="float32",
            )
            if len(pts) > 1:
                scene.add_line_segments(
                    "/roi/open", polyline_segments(pts), (255, 220, 0), thickness=0.0006
                )
        if mask_changed:
            img = geo.overlay_mask(cap.rgb, roi.mask(), (40, 220, 90))
            self.preview.image = img[::4, ::4]
            self.board_handle.image = img
        self.roi_md.content = roi.summary()


def selected_pixels(roi: RoiEditor | None) -> int:
    """Pixels the region selects (0 without a closed polygon)."""
    return 0 if roi is None or roi.is_empty else int(roi.mask().sum())
