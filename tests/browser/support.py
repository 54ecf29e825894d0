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
