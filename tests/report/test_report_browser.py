"""The report as an inspector opens it: rendered by Chromium, every section visible, every
image decoded, printable to PDF (screenshot and PDF in test-artifacts/)."""

from __future__ import annotations

from pathlib import Path

import pytest

from backend.report import ReportMeta, scan_report
from tests.browser.conftest import ARTIFACTS, CHROMIUM_ARGS

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def test_report_renders_every_section_in_chromium(
    scan_dir: Path, chromium_path: str, tmp_path: Path
) -> None:
    from playwright.sync_api import sync_playwright

    meta = ReportMeta(part_name="CFRP plate 7", qr_payloads=("hullscan:cfrp:P7",), operator="Ada")
    page_file = tmp_path / "report.html"
    page_file.write_text(scan_report(scan_dir, meta), encoding="utf-8")
    ARTIFACTS.mkdir(exist_ok=True)
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium_path, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1100, "height": 900})
            errors: list[str] = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(page_file.as_uri())
            heights = page.eval_on_selector_all(
                "section", "els => els.map(e => [e.id, e.getBoundingClientRect().height])"
            )
            assert [h[0] for h in heights] == [
                "identification", "procedure", "equipment", "coverage",
                "maps", "indications", "twin", "files",
            ]  # fmt: skip
            assert all(h > 60 for _, h in heights), heights
            images = page.eval_on_selector_all(
                "img", "els => els.map(e => [e.alt, e.complete, e.naturalWidth])"
            )
            assert len(images) >= 8 and all(ok and w > 100 for _, ok, w in images), images
            rows = page.eval_on_selector_all("#indications tbody tr", "els => els.length")
            assert rows >= 1
            page.screenshot(path=str(ARTIFACTS / "report.png"), full_page=True)
            pdf = page.pdf(path=str(ARTIFACTS / "report.pdf"), format="A4")
            assert pdf[:5] == b"%PDF-" and len(pdf) > 100_000
            assert not errors
        finally:
            browser.close()
