"""Helpers for driving the viser page: counted clicks, frame rate, canvas checks."""

from __future__ import annotations

import contextlib
import io
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

FPS_JS = """(ms) => new Promise(resolve => {
  let n = 0; const t0 = performance.now();
  function tick() { n++; if (performance.now() - t0 < ms) requestAnimationFrame(tick);
                    else resolve(n * 1000 / (performance.now() - t0)); }
  requestAnimationFrame(tick);
})"""


@dataclass
class Operator:
    """A page plus a count of the operator's clicks."""

    page: Any
    clicks: int = 0
    log: list[str] = field(default_factory=list)

    def click(self, locator: Any, what: str) -> None:
        locator.click()
        self.clicks += 1
        self.log.append(what)

    def click_canvas(self, x: float, y: float, what: str) -> None:
        self.page.mouse.click(x, y)
        self.clicks += 1
        self.log.append(what)

    def button(self, name: str) -> Any:
        return self.page.get_by_role("button", name=name, exact=True)

    def wait_text(self, text: str, timeout_s: float = 120.0) -> None:
        """Wait for ``text``; fail at once when the page's status line shows an error."""
        deadline = time.monotonic() + timeout_s
        want = self.page.get_by_text(text).first
        error = self.page.get_by_text("Error:").first
        while time.monotonic() < deadline:
            if want.is_visible():
                return
            if error.is_visible():
                raise AssertionError(f"waiting for {text!r}: {error.locator('..').inner_text()}")
            self.page.wait_for_timeout(250)
        raise AssertionError(f"{text!r} did not appear within {timeout_s} s")

    def dismiss_notifications(self) -> None:
        """Close viser's 'software WebGL' toast so it does not cover screenshots."""
        self.page.add_style_tag(content=".mantine-Notification-root { display: none; }")
        for btn in self.page.locator(".mantine-Notification-closeButton").all():
            with contextlib.suppress(Exception):  # a toast may vanish on its own
                btn.click(timeout=2000)


def frame_rate(page: Any, seconds: float = 4.0) -> float:
    """Frames per second of the page's render loop (requestAnimationFrame counter)."""
    return float(page.evaluate(FPS_JS, int(seconds * 1000)))


def canvas_std(page: Any) -> float:
    """Standard deviation of the WebGL canvas' grey levels (0 for a blank canvas)."""
    from PIL import Image

    # A page clip, not an element screenshot: at software-rendering frame rates the canvas
    # never passes Playwright's "stable for two animation frames" check in time.
    box = page.locator("canvas").first.bounding_box()
    png = page.screenshot(clip=box, timeout=180_000)
    img = np.asarray(Image.open(io.BytesIO(png)).convert("L"), dtype=np.float64)
    return float(img.std())


ORBIT_START_JS = """() => { window.__hsFrames = 0; window.__hsT0 = performance.now(); window.__hsOn = true;
  function tick() { if (!window.__hsOn) return; window.__hsFrames++; requestAnimationFrame(tick); }
  requestAnimationFrame(tick); }"""
ORBIT_STOP_JS = """() => { window.__hsOn = false;
  return window.__hsFrames * 1000 / (performance.now() - window.__hsT0); }"""


def orbit_frame_rate(page: Any, seconds: float = 4.0) -> float:
    """Frames per second while the operator drags the view around (left-button orbit).

    viser renders on demand, so an idle page's :func:`frame_rate` mostly says how long the
    once-a-second refresh blocks the page; while the view moves every frame is rendered,
    and this counts them.
    """
    box = page.locator("canvas").first.bounding_box()
    x0, y0 = box["x"] + 0.3 * box["width"], box["y"] + 0.5 * box["height"]
    page.mouse.move(x0, y0)
    page.evaluate(ORBIT_START_JS)
    page.mouse.down()
    t0 = time.monotonic()
    k = 0
    while time.monotonic() - t0 < seconds:
        k += 1
        page.mouse.move(x0 + 60 * np.sin(k / 5), y0 + 20 * np.cos(k / 5))
        page.wait_for_timeout(30)
    page.mouse.up()
    return float(page.evaluate(ORBIT_STOP_JS))


CHECK_ARM_JS = """(el) => { window.__hsLatency = null; const before = el.checked; let down = null;
  document.addEventListener('pointerdown', () => { down = performance.now(); },
                            {once: true, capture: true});
  function poll() {
    if (down !== null && el.checked !== before) { window.__hsLatency = performance.now() - down; }
    else requestAnimationFrame(poll);
  }
  requestAnimationFrame(poll); }"""


def checkbox_latency(page: Any, checkbox: Any, timeout_s: float = 60.0) -> float:
    """Seconds from pressing a GUI checkbox to the first animation frame that shows it toggled."""
    checkbox.scroll_into_view_if_needed()
    checkbox.evaluate(CHECK_ARM_JS)
    checkbox.click(force=True)
    page.wait_for_function("() => window.__hsLatency !== null", timeout=timeout_s * 1000)
    return float(page.evaluate("() => window.__hsLatency")) / 1000.0


def text_latency(page: Any, control: Any, text: Any, timeout_s: float = 180.0) -> float:
    """Seconds from clicking ``control`` until ``text`` (str or ``re.Pattern``) is on the page."""
    want = page.get_by_text(text).first
    control.scroll_into_view_if_needed()
    t0 = time.monotonic()
    control.click(force=True)
    want.wait_for(timeout=timeout_s * 1000)
    return time.monotonic() - t0
