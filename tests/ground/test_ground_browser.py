"""Browser tests of the operator console: headless Debian Chromium driven by Playwright.

Skipped with a reason when /usr/bin/chromium is absent (install with
tools/install-browser.sh). Saves a screenshot to artifacts/console.png.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import pytest

from vleo_hil import messages as m

CHROMIUM = Path("/usr/bin/chromium")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]
ARTIFACTS = Path(__file__).resolve().parents[2] / "artifacts"

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not CHROMIUM.exists(),
                       reason="/usr/bin/chromium absent: run tools/install-browser.sh"),
]


class Fsw(threading.Thread):
    """A stand-in FSW loop: 20 Hz telemetry in simulated time, commands acked."""

    def __init__(self, link: Any) -> None:
        super().__init__(daemon=True)
        self.link = link
        self.solar_W = 60.0
        self.commands: list[Any] = []
        self.stop = threading.Event()

    def run(self) -> None:
        t = 0
        i = 0
        while not self.stop.is_set():
            self.link.heartbeat(t, m.Mode.NOMINAL)
            self.link.publish(m.AttitudeEstimate(t, (1.0, 0, 0, 0), (0.001 * (i % 10), 0, 0),
                                                 (1.0, 0, 0, 0)))
            self.link.publish(m.TelemetryPoint(t, "power.solar_W", self.solar_W + 0.1 * (i % 7),
                                               i))
            self.link.publish(m.OrbitEstimate(t, (6621e3, 0, 0), (0, 7.7e3, 0), 6621e3, 0.0))
            for c in self.link.poll_commands():
                self.commands.append(c)
                self.link.ack(c, 0)
            t += 50_000_000
            i += 1
            time.sleep(0.05)


@pytest.fixture
def page(ground: Any, tmp_path: Path) -> Any:
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(
            str(tmp_path / "chromium-profile"), executable_path=str(CHROMIUM), headless=True,
            args=FLAGS, viewport={"width": 1600, "height": 1000})
        try:
            pg = ctx.new_page()
            pg.set_default_timeout(15_000)
            yield pg
        finally:
            ctx.close()


def test_console_in_browser(ground: Any, page: Any) -> None:
    link = ground.link()
    fsw = Fsw(link)
    fsw.start()
    try:
        # sign in with the printed token
        page.goto(ground.base_url + "/")
        page.fill("#token", "wrong")
        page.click("#signin")
        page.wait_for_selector("#login-error:has-text('Wrong token')")
        page.fill("#token", ground.token)
        page.click("#signin")
        row = page.wait_for_selector("#values tr[data-channel='power.solar_W']")
        # live telemetry updates
        v1 = row.query_selector("td.val").inner_text()
        page.wait_for_function(
            "v => document.querySelector(\"#values tr[data-channel='power.solar_W'] td.val\")"
            ".textContent !== v", arg=v1)
        page.wait_for_function("() => window.__vleo.rate >= 10")
        assert page.evaluate("() => window.__vleo.rate") >= 10
        # trip a limit and acknowledge the alarm
        fsw.solar_W = 200.0
        page.wait_for_selector("#alarms li[data-channel='power.solar_W'] button.ack")
        assert "RED" in page.inner_text("#alarms li[data-channel='power.solar_W']")
        page.click("#alarms li[data-channel='power.solar_W'] button.ack")
        page.wait_for_selector("#alarms li.acked[data-channel='power.solar_W']")
        # validation: an out-of-range value is refused in the form
        page.select_option("#cmd-name", "SET_VOLTAGE")
        page.fill("#cmd-params input[name='voltage_V']", "5000")
        page.click("#cmd-send")
        page.wait_for_selector("#cmd-error:has-text('voltage_V must be in')")
        assert page.is_hidden("#confirm")
        # a confirmed hazardous command and its acknowledgement from the FSW
        page.fill("#cmd-params input[name='voltage_V']", "1800")
        page.click("#cmd-send")
        page.wait_for_selector("#confirm:not([hidden])")
        page.click("#confirm-yes")
        page.wait_for_selector("#cmd-history tr[data-status='acked']")
        assert [c.name for c in fsw.commands] == ["SET_VOLTAGE"]
        assert fsw.commands[0].args == {"voltage_V": 1800.0}
        assert "SET_VOLTAGE" in page.inner_text("#cmd-history")
        page.wait_for_timeout(500)
        ARTIFACTS.mkdir(exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "console.png"), full_page=True)
        assert (ARTIFACTS / "console.png").stat().st_size > 10_000
    finally:
        fsw.stop.set()
        fsw.join(5)
        link.close()
