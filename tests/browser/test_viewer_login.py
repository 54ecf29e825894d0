"""Logging in, in a real Chromium: the 3D page and the static pages behind the API's login.

The service runs with users (an operator, a reviewer). The browser is sent to the login
page, logs in with the operator's token, gets the 3D page through ``/viewer/`` and presses
*Capture*: the capture job is recorded as the operator's. The static pages send a browser
without a session to the login page, and show the parts after it.
"""

from __future__ import annotations

from typing import Any

import httpx
import pytest

from tests.security.test_auth import OPERATOR, REVIEWER, auth_settings

from .conftest import running_service
from .support import Operator

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def test_operator_logs_in_and_captures_as_themselves(
    tmp_path_factory: pytest.TempPathFactory, chromium: Any
) -> None:
    settings = auth_settings(tmp_path_factory.mktemp("login"))
    with running_service(settings) as (url, _viewer):
        page = chromium.new_page(viewport={"width": 1280, "height": 800})
        page.goto(f"{url}/viewer/")
        assert "/login?next=/viewer/" in page.url
        page.fill("#token", "wrong-token")
        page.click("button[type=submit]")
        page.get_by_text("the token is not valid").wait_for(timeout=20000)
        page.fill("#token", OPERATOR)
        page.click("button[type=submit]")
        page.wait_for_url(f"{url}/viewer/", timeout=20000)
        op = Operator(page)
        op.wait_text("Press Capture")
        op.dismiss_notifications()
        op.click(op.button("Capture"), "Capture")
        op.wait_text("Tick Draw on image", timeout_s=180)
        jobs = httpx.get(
            f"{url}/api/v1/jobs", headers={"Authorization": f"Bearer {REVIEWER}"}
        ).json()["data"]
        assert [(j["kind"], j["created_by"]) for j in jobs] == [("sim.capture", "alice")]

        page.goto(f"{url}/jobs")
        page.get_by_text("sim.capture").first.wait_for(timeout=20000)
        other = chromium.new_page()
        other.goto(f"{url}/")
        other.wait_for_url("**/login?next=%2F", timeout=20000)
        other.close()
        page.close()
