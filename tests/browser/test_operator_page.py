"""The operator's path through the 3D page and the static pages, in a real Chromium.

Page open → capture → region → plan → scan of ``hull_section``, with every click counted
(goal ≤ 10), screenshots under ``test-artifacts/``, and the canvas checked for content.
"""

from __future__ import annotations

import json
import re
import time
from typing import Any

import numpy as np
import pytest

from frontend.viewer._display import CLOUD_BUDGET, MESH_BUDGET

from .conftest import ARTIFACTS, PART_QR, Cell
from .support import (
    Operator,
    canvas_std,
    checkbox_latency,
    frame_rate,
    orbit_frame_rate,
    text_latency,
)

pytestmark = [pytest.mark.browser, pytest.mark.slow]

VIEWPORT = {"width": 1280, "height": 800}


def _shot(page: Any, name: str) -> None:
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / f"{name}.png"))


@pytest.mark.timeout(1500)
def test_capture_region_plan_scan_and_history(cell: Cell, chromium: Any) -> None:
    page = chromium.new_page(viewport=VIEWPORT)
    op = Operator(page)
    page.goto(cell.viewer_url)
    op.wait_text("Press Capture")
    op.dismiss_notifications()
    row = page.locator(".mantine-Flex-root", has=page.locator("label", has_text="Part QR"))
    row.locator("input").last.fill(PART_QR)  # typed, or scanned by a QR reader
    op.clicks += 1
    op.log.append("part QR field")
    page.wait_for_timeout(500)
    op.click(op.button("Capture"), "Capture")
    op.wait_text("Tick Draw on image")
    page.wait_for_timeout(1500)
    assert canvas_std(page) > 10.0, "the 3D canvas is blank after the capture"
    _shot(page, "01_capture")

    op.click(page.get_by_label("Draw on image"), "Draw on image")
    op.wait_text("click the region's corners")
    page.wait_for_timeout(1500)
    box = page.locator("canvas").first.bounding_box()
    assert box is not None
    # A small square (~6 % of the image width) keeps the simulated scan short.
    corners = [(0.40, 0.40), (0.46, 0.40), (0.46, 0.50), (0.40, 0.50)]
    for i, (fx, fy) in enumerate(corners):
        op.click_canvas(box["x"] + fx * box["width"], box["y"] + fy * box["height"], "corner")
        op.wait_text(f"drawing: {i + 1} point")
    op.click(op.button("Close polygon"), "Close polygon")
    op.wait_text("1 polygon,")
    roi = cell.viewer.app.roi
    assert roi is not None and len(roi.polygons) == 1
    poly = roi.polygons[0]
    # Clicks at the canvas fractions land at the same fractions of the image (±3 %):
    # the view was snapped to the capture camera, whose image fills the canvas height.
    W, H = roi.width, roi.height
    v_frac = poly[:, 1] / H
    assert np.all(np.abs(np.diff(np.sort(v_frac))[[0, 2]]) < 0.01)  # two rows of corners
    # 10 % of the canvas height is 10 % / 1.04 of the image (the view has a 4 % margin).
    assert abs((v_frac.max() - v_frac.min()) - 0.10 / 1.04) < 0.02
    selected = int(roi.mask().sum())
    assert 0.002 * W * H < selected < 0.02 * W * H
    page.wait_for_timeout(1500)
    _shot(page, "02_region")

    kinds = set(
        cell.http.get("/api/v1/jobs/kinds").json()["data"][i]["name"]
        for i in range(cell.http.get("/api/v1/jobs/kinds").json()["count"])
    )
    if "plan" in kinds:
        op.click(op.button("Plan"), "Plan")
        op.wait_text("Press Run scan", timeout_s=300)
        assert cell.viewer.app.flow.plan is not None
        page.wait_for_timeout(1500)
        _shot(page, "03_plan")
    else:
        op.wait_text("Planning not available")
        assert page.get_by_role("button", name="Plan", exact=True).is_disabled()
    if "scan" in kinds:
        op.click(op.button("Run scan"), "Run scan")
        op.wait_text("waypoint", timeout_s=300)  # live progress while the robot moves
        page.wait_for_timeout(3000)
        _shot(page, "04_scan_running")
        op.wait_text("contact samples", timeout_s=900)
        flow = cell.viewer.app.flow
        assert flow.progress.value == pytest.approx(100.0)
        assert len(flow._path) > 10, "no contact path was drawn"
        assert flow.twin is not None and "amplitude" in flow.twin.layers
        page.wait_for_timeout(2000)
        _shot(page, "05_twin")
    else:
        op.wait_text("Scanning not available")
        assert page.get_by_role("button", name="Run scan", exact=True).is_disabled()

    report = {
        "clicks": op.clicks,
        "log": op.log,
        "plan_available": "plan" in kinds,
        "scan_available": "scan" in kinds,
    }
    ARTIFACTS.mkdir(exist_ok=True)
    (ARTIFACTS / "operator_clicks.json").write_text(json.dumps(report, indent=1))
    # Part QR + Capture + Draw + 4 corners + Close + Plan + Run scan = 10.
    assert op.clicks <= 10, op.log

    # The capture is in the part's history, reachable from the parts page by its QR code.
    hist = chromium.new_page(viewport=VIEWPORT)
    hist.goto(f"{cell.api_url}/")
    hist.get_by_label("search").fill(PART_QR)
    hist.get_by_role("button", name="Open by exact QR payload").click()
    hist.wait_for_url("**/part?id=*")
    hist.get_by_text("RGB-D capture").first.wait_for(timeout=20000)
    assert hist.locator("#history li[data-kind=capture]").count() >= 1
    assert hist.locator("#history li[data-kind=capture] img").count() >= 1
    hist.wait_for_timeout(500)
    _shot(hist, "06_history")

    if "scan" in kinds:
        # The scan's twin is in the part's history: reopen it on the 3D page from there.
        hist.get_by_text("digital twin of the scan").first.wait_for(timeout=20000)
        assert hist.locator("#history li[data-kind=twin] a[data-open3d]").count() >= 1
        page.get_by_text("Earlier twins").first.click()
        op.button("Part's twins").click()
        op.wait_text("1 twin of")
        op.button("Open twin").click()
        op.wait_text("with A-scans")
        assert cell.viewer.app.flow.twin is not None
        page.wait_for_timeout(1000)
        _shot(page, "06b_earlier_twin")


def test_jobs_page_follows_a_job_live(cell: Cell, chromium: Any) -> None:
    page = chromium.new_page(viewport=VIEWPORT)
    page.goto(f"{cell.api_url}/jobs")
    page.locator("#msg").get_by_text("live updates").wait_for(timeout=20000)
    job = cell.http.post(
        "/api/v1/jobs", json={"kind": "selftest.sleep", "params": {"seconds": 6, "steps": 6}}
    ).json()
    row = page.locator(f"#job-{job['id']}")
    row.wait_for(timeout=20000)
    # Progress arrives over SSE while the job runs, then the final state.
    deadline = time.monotonic() + 60
    seen: set[str] = set()
    while time.monotonic() < deadline:
        seen.add(row.locator(".state").inner_text())
        if "succeeded" in seen:
            break
        page.wait_for_timeout(200)
    assert "succeeded" in seen and ({"running"} & seen or {"queued"} & seen), seen
    assert row.locator(".pct").inner_text() == "100 %"
    _shot(page, "07_jobs")


def _wavy_twin(n: int = 316) -> Any:
    """A twin of (n+1)² vertices and 2n² triangles (n = 316: 199 712) with NDT-like layers."""
    import trimesh

    from frontend.viewer._results import TwinView

    x, y = np.meshgrid(np.linspace(-0.5, 0.5, n + 1), np.linspace(-0.5, 0.5, n + 1))
    z = 0.05 * np.sin(8 * x) * np.cos(8 * y) + 1.2
    verts = np.stack([x.ravel() + 0.8, y.ravel(), z.ravel()], axis=1)
    i = (np.arange(n)[:, None] * (n + 1) + np.arange(n)[None, :]).ravel()
    faces = np.concatenate(
        [np.stack([i, i + 1, i + n + 2], 1), np.stack([i, i + n + 2, i + n + 1], 1)]
    )
    r = np.hypot(x.ravel(), y.ravel())
    layers = {"amplitude": np.cos(12 * r), "friction": 0.2 + 0.05 * x.ravel()}
    scanned = x.ravel() < 0.3
    return TwinView(trimesh.Trimesh(verts, faces, process=False), layers, {}, scanned)


OVERVIEW_TARGET = np.array([0.8, 0.0, 0.8])


def _pixel_of(page: Any, p_base: np.ndarray) -> tuple[float, float]:
    """Page pixel of a base-frame point in the view ``view_overview(OVERVIEW_TARGET)`` sets."""
    box = page.locator("canvas").first.bounding_box()
    eye = OVERVIEW_TARGET + np.array([-1.2, -1.4, 1.0])
    f = (OVERVIEW_TARGET - eye) / np.linalg.norm(OVERVIEW_TARGET - eye)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    d = p_base - eye
    t = np.tan(np.deg2rad(25.0)) * (d @ f)  # half of the 50 degree vertical field of view
    x = (d @ r) / (t * box["width"] / box["height"])
    y = (d @ u) / t
    return box["x"] + 0.5 * box["width"] * (1 + x), box["y"] + 0.5 * box["height"] * (1 - y)


PICKED = re.compile(r"Point \(0\.[56]\d\d, -0\.[12]\d\d, ")
"""The pick's text as the page shows it."""
PICKED_MD = re.compile(r"\*\*Point\*\* \(0\.[56]\d\d, -0\.[12]\d\d, ")
"""The same in the markdown the server sends (``**Point** (x, y, z) m, vertex …``)."""


def _pick_latency(page: Any, app: Any, tries: int = 4) -> float:
    """Seconds from a click on the twin to its values in the GUI (browser ray, server pick).

    Under load the browser may still be applying the overview camera or parsing a just-sent
    mesh when the click lands; then the click picks elsewhere or nothing, and it is retried
    with the view set again. The latency is that of the click that picked the right point.
    """
    x, y = _pixel_of(page, np.array([0.6, -0.2, 1.2 + 0.05 * np.sin(-1.6) * np.cos(-1.6)]))
    seen = []
    for _ in range(tries):
        app.flow.pick_md.content = "picking …"
        page.get_by_text("picking …").wait_for(timeout=60_000)
        t0 = time.monotonic()
        page.mouse.click(x, y)
        deadline = t0 + 45.0
        while time.monotonic() < deadline and app.flow.pick_md.content == "picking …":
            page.wait_for_timeout(100)
        content = app.flow.pick_md.content
        if PICKED_MD.search(content):
            page.get_by_text(PICKED).wait_for(timeout=60_000)
            return time.monotonic() - t0
        seen.append(content[:60])
        app.view_overview(OVERVIEW_TARGET)
        page.wait_for_timeout(5000)
    raise AssertionError(f"no click picked the twin's point in {tries} tries: {seen}")


def _measure_level(page: Any, app: Any, name: str) -> dict[str, Any]:
    """Frame rates, latencies of a GUI and a 3D click, a blank-canvas check at this detail."""
    app.view_overview(OVERVIEW_TARGET)
    page.wait_for_timeout(5000)
    fps = frame_rate(page)
    orbit = orbit_frame_rate(page)
    app.view_overview(OVERVIEW_TARGET)
    page.wait_for_timeout(2000)
    pick = _pick_latency(page, app)
    latency = checkbox_latency(page, page.get_by_label("Show normals"))
    std = canvas_std(page)
    _shot(page, f"08_fps_{name}")
    return {
        "cloud_points_shown": app.display.cloud_shown,
        "twin_triangles_shown": app.display.mesh_shown,
        "fps_raf": fps,
        "fps_orbit": orbit,
        "checkbox_latency_s": latency,
        "pick_latency_s": pick,
        "canvas_std": std,
    }


@pytest.mark.timeout(1200)
def test_frame_rate_with_full_cloud_and_200k_triangles(cell: Cell, chromium: Any) -> None:
    app = cell.viewer.app
    page = chromium.new_page(viewport=VIEWPORT)
    page.set_default_timeout(180_000)  # software rendering of 200k triangles on a loaded machine
    op = Operator(page)
    page.goto(cell.viewer_url)
    op.wait_text("Status:")
    op.button("Capture").wait_for(timeout=60000)
    op.dismiss_notifications()
    page.wait_for_timeout(2000)
    idle = {"fps_raf": frame_rate(page), "fps_orbit": orbit_frame_rate(page)}
    app.draw_cb.value = False
    app.stride.value = 1  # the full 1280 x 720 cloud
    op.click(op.button("Capture"), "Capture")
    op.wait_text("Tick Draw on image", timeout_s=300)
    # Through the page's twin path, as after a scan: layers, un-scanned highlight, picking.
    twin = _wavy_twin()
    app.run_action("twin", lambda: app.flow.show_twin(twin))
    app.last_action.result(timeout=300)
    op.wait_text("199,712 triangles, showing", timeout_s=300)
    levels = {"default_detail": _measure_level(page, app, "default_detail")}
    toggle_full = text_latency(
        page, page.get_by_label("Full resolution"), "199,712 triangles, showing all"
    )
    levels["full_resolution"] = _measure_level(page, app, "full_resolution")
    levels["full_resolution"]["toggle_latency_s"] = toggle_full
    # viser's own lighting on top (environment map, shadows): the page as it was before.
    page.get_by_label("Shadows and reflections").click(force=True)
    levels["full_resolution_viser_lighting"] = _measure_level(page, app, "full_viser_lighting")
    page.get_by_label("Shadows and reflections").click(force=True)
    toggle_default = text_latency(
        page, page.get_by_label("Full resolution"), re.compile(r"199,712 triangles, showing \d")
    )
    levels["default_detail"]["toggle_latency_s"] = toggle_default
    # Picking uses the full twin whatever is drawn: a vertical ray at a grid vertex.
    info = twin.pick(np.array([0.8 + 0.1, 0.1, 2.0]), np.array([0.0, 0.0, -1.0]))
    assert info is not None and "vertex" in info.markdown
    app.flow.clear()
    result = {
        "renderer": page.evaluate(
            "() => { const g = document.createElement('canvas').getContext('webgl2');"
            " const e = g && g.getExtension('WEBGL_debug_renderer_info');"
            " return e ? g.getParameter(e.UNMASKED_RENDERER_WEBGL) : 'unknown'; }"
        ),
        "viewport": VIEWPORT,
        "cloud_points": app.cloud_points,
        "twin_triangles": len(twin.mesh.faces),
        "idle_scene": idle,
        **levels,
    }
    ARTIFACTS.mkdir(exist_ok=True)
    (ARTIFACTS / "frame_rate.json").write_text(json.dumps(result, indent=1))
    default, full = levels["default_detail"], levels["full_resolution"]
    assert app.cloud_points > 800_000  # the full image, not a subsample
    assert full["cloud_points_shown"] == app.cloud_points
    assert full["twin_triangles_shown"] == len(twin.mesh.faces)
    assert default["cloud_points_shown"] <= CLOUD_BUDGET
    assert default["twin_triangles_shown"] <= MESH_BUDGET
    for level in levels.values():
        assert level["canvas_std"] > 10.0, "blank canvas"
    # Within the budget the page is not blocked while the view is still (the page before
    # this panel: ~1 frame/s; full resolution: 0.9-22 over the runs seen, so only the default
    # level gets a floor), and a moving view renders faster than with everything sent. (The
    # orbit rate at full resolution is paced by the few drag events the page can take.)
    assert default["fps_raf"] > 10.0, levels
    assert default["fps_orbit"] > full["fps_orbit"], levels
