"""Plan, scan and twin panels of the operator page.

Each panel submits a job over REST, follows its event stream and draws what came back.
A panel whose job kind the service does not offer shows "not available" and stays
disabled, so the page never pretends to do what the service cannot.
"""

from __future__ import annotations

import threading
import time
from typing import TYPE_CHECKING, Any

import numpy as np
import viser

from . import _geometry as geo
from ._identity import event_session
from ._results import PlanView, TwinView, fetch_plan, fetch_twin, tcp_positions
from ._scene import polyline_segments, reset_group
from ._sessions import SessionPanel
from ._twins import TwinHistoryPanel
from .errors import RoiEditError, ViewerError

if TYPE_CHECKING:
    from ._context import WorkflowContext

STATE_HZ = 30.0
"""Most robot updates per second sent to the browser (the scan publishes at >= 20 Hz)."""

CONTACT_FORCE_N = 5.0
"""Pressing force above which a robot state counts as in contact (docs/scan-format.md) [N]."""

START_STRATEGIES = ("longest", "closest", "shortest")
"""Alg. 3 start choice: longest collision-free chain, closest to now, least joint travel."""


class WorkflowPanels:
    """GUI folders 3 (plan), 4 (scan) and 5 (twin) and their actions.

    Args:
        ctx: The page: server, worker thread, API, status line, capture and region,
            cell choice, robots and the *Display* panel.
    """

    def __init__(self, ctx: WorkflowContext) -> None:
        self.ctx = ctx
        self.plan: PlanView | None = None
        self.plan_id: str | None = None
        self.scan_job: str | None = None
        self._path: list[np.ndarray] = []
        self._last_draw = 0.0
        self._lock = threading.Lock()
        gui = ctx.server.gui
        with gui.add_folder("3 · Plan"):
            self.direction = gui.add_dropdown("Raster along", options=("rows", "cols"))
            self.spacing = gui.add_number("Spacing [mm]", initial_value=20.0, min=2.0, max=100.0)
            self.step = gui.add_number("Step [mm]", initial_value=10.0, min=1.0, max=50.0)
            self.speed = gui.add_number("Speed [mm/s]", initial_value=20.0, min=1.0, max=30.0)
            self.start = gui.add_dropdown("Start", options=START_STRATEGIES)
            self.plan_btn = gui.add_button("Plan", icon=viser.Icon.ROUTE)
            self.show_normals = gui.add_checkbox("Show normals", initial_value=True)
            self.plan_md = gui.add_markdown("No plan yet.")
        with gui.add_folder("4 · Scan"):
            self.scan_btn = gui.add_button("Run scan", icon=viser.Icon.PLAYER_PLAY)
            self.cancel_btn = gui.add_button("Cancel scan", color="red")
            self.progress = gui.add_progress_bar(0.0)
            self.scan_md = gui.add_markdown("No scan yet.")
        self._ascan_plot: viser.GuiUplotHandle | None = None
        self.normals_h: viser.LineSegmentsHandle | None = None
        self._twin_folder = gui.add_folder("5 · Twin")
        with self._twin_folder:
            self.layer = gui.add_dropdown("Layer", options=("none",))
            self.unscanned = gui.add_checkbox("Show un-scanned areas", initial_value=True)
            self.colorbar = gui.add_image(geo.colorbar_image(), label="colour bar")
            self.colorbar_md = gui.add_markdown("")
            self.pick_md = gui.add_markdown("Twin not available yet.")
            self.history = TwinHistoryPanel(ctx, show_twin=self.show_twin)
            self.session = SessionPanel(ctx, show_twin=self.show_twin)
        self.plan_btn.on_click(lambda e: ctx.run_action("plan", self._plan, e))
        self.scan_btn.on_click(lambda e: ctx.run_action("scan", self._scan, e))
        self.cancel_btn.on_click(self._cancel)
        self.show_normals.on_update(lambda _: self._toggle_normals())
        self.twin: TwinView | None = None
        self.layer.on_update(lambda _: self._show_layer())
        self.unscanned.on_update(lambda _: self._show_layer())

    # Availability ----------------------------------------------------------------------

    def update_availability(self, kinds: set[str]) -> None:
        """Disable the panels whose job kind the service lacks, saying so."""
        if "plan" not in kinds:
            self.plan_btn.disabled = True
            self.plan_md.content = "Planning **not available**: the service has no `plan` job."
        if "scan" not in kinds:
            self.scan_btn.disabled = True
            self.cancel_btn.disabled = True
            self.scan_md.content = "Scanning **not available**: the service has no `scan` job."
            self.pick_md.content = "Twin **not available** (it comes from a scan)."

    def clear(self) -> None:
        for name in ("/plan", "/scan", "/twin"):
            reset_group(self.ctx.server, name)
        self.plan = None
        self.plan_id = None
        self.twin = None
        self.ctx.ghost.visible = False
        self.ctx.display.clear_mesh()

    # Plan ------------------------------------------------------------------------------

    def plan_params(self) -> dict[str, Any]:
        """Params of the ``plan`` job from the current capture, region and options."""
        capture_id, editor = self.ctx.capture_id, self.ctx.roi
        if capture_id is None or editor is None:
            raise ViewerError("take a capture and draw a region first")
        try:
            roi = editor.roi()
        except RoiEditError as exc:
            raise ViewerError(str(exc)) from exc
        return {
            "capture_id": capture_id,
            "roi": roi.to_json(),
            "options": {
                "direction": self.direction.value,
                "spacing_m": float(self.spacing.value) / 1000.0,
                "step_m": float(self.step.value) / 1000.0,
                "strategy": self.start.value,
            },
        }

    def _plan(self) -> None:
        ctx = self.ctx
        params = self.plan_params()
        ctx.set_status("planning …")
        job_id = ctx.api.submit_job("plan", params, part_id=ctx.part_id)
        outcome = ctx.api.follow(job_id, ctx.progress_status("plan"))
        if outcome.state != "succeeded" or outcome.result is None:
            raise ViewerError(f"plan job {job_id} {outcome.state}: {outcome.error}")
        plan = fetch_plan(ctx.api, outcome.result)
        if not plan.plan_id:  # a scan names the stored plan, never its document
            raise ViewerError(f"plan job {job_id} stored no plan row")
        self.plan, self.plan_id = plan, plan.plan_id
        ctx.end_drawing()
        self.show_plan(plan)
        if len(plan.points):
            ctx.view_overview(plan.points.mean(axis=0))
        ctx.set_status(
            f"plan `{plan.plan_id}`: {len(plan.points)} waypoints, "
            f"{len(plan.rejected)} rejected. Press **Run scan**."
        )

    def show_plan(self, plan: PlanView) -> None:
        """Path, waypoint normals, rejected waypoints (red) and the start configuration (ghost)."""
        scene = self.ctx.server.scene
        reset_group(self.ctx.server, "/plan")
        if len(plan.points) > 1:
            scene.add_line_segments(
                "/plan/path", polyline_segments(plan.points), (0, 120, 255), thickness=0.002
            )
        if len(plan.points):
            scene.add_point_cloud(
                "/plan/waypoints",
                plan.points.astype(np.float32),
                (0, 120, 255),
                point_size=0.004,
                precision="float32",
            )
            tips = plan.points + 0.03 * plan.normals
            seg = np.stack([plan.points, tips], axis=1).astype(np.float32)
            self.normals_h = scene.add_line_segments(
                "/plan/normals",
                seg,
                (0, 200, 200),
                thickness=0.0008,
                visible=bool(self.show_normals.value),
            )
        if len(plan.rejected):
            scene.add_point_cloud(
                "/plan/rejected",
                plan.rejected.astype(np.float32),
                (230, 30, 30),
                point_size=0.008,
                precision="float32",
            )
        if plan.q_start is not None:
            self.ctx.ghost.set_q(plan.q_start)
            self.ctx.ghost.visible = True
        self.plan_md.content = (
            f"**{len(plan.points)}** waypoints, **{len(plan.rejected)}** rejected (red); "
            f"start configuration shown as a ghost. {plan.summary}"
        )

    def _toggle_normals(self) -> None:
        h = self.normals_h
        if h is not None:
            h.visible = bool(self.show_normals.value)

    # Scan ------------------------------------------------------------------------------

    def scan_params(self) -> dict[str, Any]:
        if self.plan_id is None:
            raise ViewerError("plan first: the scan follows a plan")
        ctx = self.ctx
        params: dict[str, Any] = {
            "scene": ctx.scene_name,
            "station": ctx.station,
            "plan_id": self.plan_id,
            "speed": float(self.speed.value) / 1000.0,
        }
        if ctx.part_id:
            params["part_id"] = ctx.part_id
        return params

    def _scan(self) -> None:
        ctx = self.ctx
        params = self.scan_params()
        self._path = []
        reset_group(ctx.server, "/scan")
        self.progress.value = 0.0  # type: ignore[misc]
        job_id = ctx.api.submit_job("scan", params, part_id=ctx.part_id)
        self.scan_job = job_id
        ctx.set_status(f"scan `{job_id}` running …")
        outcome = ctx.api.follow(job_id, self._on_scan_event)
        self._draw_path(force=True)
        self.scan_job = None
        if outcome.state != "succeeded" or outcome.result is None:
            raise ViewerError(f"scan job {job_id} {outcome.state}: {outcome.error}")
        self.progress.value = 100.0  # type: ignore[misc]
        summary = outcome.result.get("summary") or {}
        self.scan_md.content = (
            f"scan `{outcome.result.get('scan_id')}` done: {len(self._path)} contact samples, "
            f"coverage {100 * float(summary.get('coverage_fraction') or 0):.0f} %, "
            f"force {summary.get('force_mean_n') or 0:.1f} ± {summary.get('force_std_n') or 0:.1f} N."
        )
        ctx.set_status(f"scan `{job_id}` succeeded; inspect the twin below.")
        twin = fetch_twin(ctx.api, outcome.result)
        if twin is not None:
            self.show_twin(twin)

    def _on_scan_event(self, ev: dict[str, Any]) -> None:
        kind = ev.get("type")
        if kind == "state" and ev.get("state") == "interrupted":
            # the worker stopped mid-motion: nothing moves until an operator decides
            self.ctx.set_status(
                f"scan interrupted: {ev.get('message')} "
                f"(`hullscan jobs resume|abort {ev.get('job_id')}`, or Cancel)",
                error=True,
            )
        if kind in ("progress", "state") and ev.get("progress") is not None:
            p = float(ev["progress"])
            self.progress.value = 100.0 * p  # type: ignore[misc]
            self.scan_md.content = f"{ev.get('stage') or ev.get('state')}: {100 * p:.0f} %"
        elif kind == "telemetry" and ev.get("topic") == "robot.state":
            data = ev.get("data") or {}
            q = data.get("q")
            if q is None:
                return
            if float(data.get("force_n", 0.0)) > CONTACT_FORCE_N:
                T = data.get("T_base_tcp")
                tcp = np.asarray(T)[:3, 3] if T is not None else tcp_positions(q)[0]
                self._path.append(np.asarray(tcp, dtype=np.float64))
            now = time.monotonic()
            if now - self._last_draw >= 1.0 / STATE_HZ:
                self._last_draw = now
                self.ctx.robot.set_q(q)
                self._draw_path()

    def _draw_path(self, *, force: bool = False) -> None:
        if len(self._path) > 1:
            self.ctx.server.scene.add_line_segments(
                "/scan/contact_path",
                polyline_segments(np.asarray(self._path)),
                (255, 60, 160),
                thickness=0.003,
            )

    def _cancel(self, event: Any) -> None:
        if self.scan_job is not None:
            try:
                with self.ctx.api.acting_as(event_session(self.ctx.server, event)):
                    self.ctx.api.cancel_job(self.scan_job)
            except ViewerError as exc:
                self.ctx.set_status(str(exc), error=True)

    # Twin ------------------------------------------------------------------------------

    def show_twin(self, twin: TwinView) -> None:
        """Load a twin for inspection: layer choice, colours, clicks (full-resolution data)."""
        self.twin = twin
        self.ctx.display.clear_mesh()
        self.layer.options = ("none", *twin.layers)
        value = twin.layers[0] if twin.layers else "none"
        if self.layer.value == value:
            self._show_layer()
        else:
            self.layer.value = value  # type: ignore[misc]  # its on_update draws the twin
        twin.prepare_picking()
        self.pick_md.content = (
            f"Twin: {len(twin.mesh.faces):,} triangles; un-scanned areas magenta. "
            "Click the twin for the values and the A-scan there."
        )

    def redraw_twin(self) -> None:
        self._show_layer()

    def _show_layer(self) -> None:
        twin = self.twin
        if twin is None:
            return
        name = self.layer.value
        colours, (lo, hi) = twin.colours(name, show_unscanned=bool(self.unscanned.value))
        # Drawn within the Display panel's budget; the click handler picks on the full mesh.
        handle = self.ctx.display.show_mesh("/twin/mesh", twin.mesh, colours)
        handle.on_click(self._on_twin_click)
        unit = twin.units.get(name, "")
        self.colorbar_md.content = f"{name}: {lo:.3g} … {hi:.3g} {unit}" if name != "none" else ""

    def _on_twin_click(self, event: Any) -> None:
        twin = self.twin
        if twin is None:
            return
        info = twin.pick(np.asarray(event.ray_origin), np.asarray(event.ray_direction))
        self.pick_md.content = info.markdown if info is not None else "missed the twin"
        if info is not None and info.ascan is not None:
            t, a = info.ascan
            if self._ascan_plot is not None:
                self._ascan_plot.remove()
            with self._twin_folder:
                self._ascan_plot = self.ctx.server.gui.add_uplot(
                    data=(t, a),
                    series=({"label": "t [µs]"}, {"label": "A-scan", "stroke": "blue"}),
                    title="A-scan at the click",
                    aspect=2.0,
                )
