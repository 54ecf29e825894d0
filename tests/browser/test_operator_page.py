"""The operator's path through the 3D page and the static pages, in a real Chromium.

Page open → capture → region → plan → scan of ``hull_section``, with every click counted
(goal ≤ 10), screenshots under ``test-artifacts/``, and the canvas checked for content.
"""

from __future__ import annotations

import json
import time
from typing import Any

import numpy as np
import pytest

from .conftest import ARTIFACTS, PART_QR, Cell
from .support import Operator, canvas_std, frame_rate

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


def test_frame_rate_with_full_cloud_and_200k_triangles(cell: Cell, chromium: Any) -> None:
    app = cell.viewer.app
    page = chromium.new_page(viewport=VIEWPORT)
    op = Operator(page)
    page.goto(cell.viewer_url)
    op.wait_text("Status:")
    op.button("Capture").wait_for(timeout=60000)
    op.dismiss_notifications()
    page.wait_for_timeout(2000)
    idle = frame_rate(page)
    app.draw_cb.value = False
    app.stride.value = 1  # the full 1280 x 720 cloud
    op.click(op.button("Capture"), "Capture")
    op.wait_text("Tick Draw on image", timeout_s=300)
    app.view_overview(np.array([0.8, 0.0, 0.6]))
    n = 316  # a 317 x 317 vertex grid: 2·316² = 199 712 triangles
    x, y = np.meshgrid(np.linspace(-0.5, 0.5, n + 1), np.linspace(-0.5, 0.5, n + 1))
    z = 0.05 * np.sin(8 * x) * np.cos(8 * y) + 1.2
    verts = np.stack([x.ravel() + 0.8, y.ravel(), z.ravel()], axis=1).astype(np.float32)
    i = np.arange(n)[:, None] * (n + 1) + np.arange(n)[None, :]
    a, b, c, d = i.ravel(), i.ravel() + 1, i.ravel() + n + 1, i.ravel() + n + 2
    faces = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)]).astype(np.uint32)
    app.server.scene.add_mesh_simple("/bench/mesh", verts, faces, color=(150, 170, 200))
    page.wait_for_timeout(5000)
    loaded = frame_rate(page)
    assert canvas_std(page) > 10.0
    _shot(page, "08_fps_load")
    app.server.scene.remove_by_name("/bench")
    result = {
        "renderer": page.evaluate(
            "() => { const g = document.createElement('canvas').getContext('webgl2');"
            " const e = g && g.getExtension('WEBGL_debug_renderer_info');"
            " return e ? g.getParameter(e.UNMASKED_RENDERER_WEBGL) : 'unknown'; }"
        ),
        "viewport": VIEWPORT,
        "cloud_points": app.cloud_points,
        "mesh_triangles": len(faces),
        "fps_idle_scene": idle,
        "fps_full_cloud_and_mesh": loaded,
    }
    (ARTIFACTS / "frame_rate.json").write_text(json.dumps(result, indent=1))
    assert app.cloud_points > 800_000  # the full image, not a subsample
    assert loaded > 0.0
