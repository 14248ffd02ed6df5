"""Browser tests of the operator console: headless Debian Chromium driven by Playwright.

Skipped with a reason when /usr/bin/chromium is absent (install with
tools/install-browser.sh). Saves a screenshot to artifacts/console.png.
"""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from vleo_hil import messages as m

ARTIFACTS = Path(__file__).resolve().parents[2] / "artifacts"

pytestmark = pytest.mark.browser


class Fsw(threading.Thread):
    """A stand-in FSW loop: 20 Hz telemetry in simulated time, commands acked."""

    def __init__(self, link: Any) -> None:
        super().__init__(daemon=True)
        self.link = link
        self.solar_W = 60.0
        self.script: list[float] = []  # solar_W values to send first, one per cycle
        self.commands: list[Any] = []
        self.stop = threading.Event()

    def run(self) -> None:
        t = 0
        i = 0
        while not self.stop.is_set():
            self.link.heartbeat(t, m.Mode.NOMINAL)
            self.link.publish(m.AttitudeEstimate(t, (1.0, 0, 0, 0), (0.001 * (i % 10), 0, 0),
                                                 (1.0, 0, 0, 0)))
            solar = self.script.pop(0) if self.script else self.solar_W + 0.1 * (i % 7)
            self.link.publish(m.TelemetryPoint(t, "power.solar_W", solar, i))
            # a slowly moving orbit: the altitude plot gets a curve, the map a track
            ang = 1e-3 * i
            self.link.publish(m.OrbitEstimate(
                t, (6621e3 * math.cos(ang), 6621e3 * math.sin(ang), 1e3 * (i % 50)),
                (-7.7e3 * math.sin(ang), 7.7e3 * math.cos(ang), 0), 6621e3, 0.0))
            for c in self.link.poll_commands():
                self.commands.append(c)
                self.link.ack(c, 0, f"{c.name} done")
            t += 50_000_000
            i += 1
            time.sleep(0.05)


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
        # plots: uPlot with axes (ticks) and legends, UTC on x
        page.wait_for_function("() => window.__vleo.plots.length === 6 && "
                               "window.__vleo.plots.filter(p => p.t.length).length >= 4 && "
                               "window.__vleo.plots.every(p => !p.t.length || "
                               "(p.u.axes[0]._splits.length >= 2 && "
                               "p.u.axes[2]._splits.length >= 2))")
        assert page.locator("#plots .u-legend").count() == 6
        legend = page.inner_text("#plots .plot[data-title='Wheel speeds'] .u-legend")
        assert "rw3.speed_rpm [rpm]" in legend  # not cut off
        assert page.locator("#plots .plot[data-title='Body rates'] .u-axis").count() == 3
        # the altitude series: archive history and live samples merged in time order
        page.wait_for_function("() => { const p = window.__vleo.plots.find("
                               "x => x.title === 'Altitude history'); return p.t.length > 40; }")
        assert page.evaluate("() => window.__vleo.plots.every(p => p.monotonic())")
        # zoom: a drag across the body-rate plot narrows its x range and stops following
        over = page.locator("#plots .plot[data-title='Body rates'] .u-over")
        box = over.bounding_box()
        span0 = page.evaluate("() => { const u = window.__vleo.plots[0].u; "
                              "return u.scales.x.max - u.scales.x.min; }")
        page.mouse.move(box["x"] + box["width"] * 0.3, box["y"] + box["height"] / 2)
        page.mouse.down()
        page.mouse.move(box["x"] + box["width"] * 0.6, box["y"] + box["height"] / 2, steps=8)
        page.mouse.up()
        page.wait_for_function("() => !window.__vleo.plots[0].follow")
        span1 = page.evaluate("() => { const u = window.__vleo.plots[0].u; "
                              "return u.scales.x.max - u.scales.x.min; }")
        assert span1 < 0.5 * span0
        page.click("#plots .plot[data-title='Body rates'] button.live")
        assert page.evaluate("() => window.__vleo.plots[0].follow")
        # the map draws the coastlines and the track
        page.wait_for_function("() => window.__vleo.coastDrawn > 100 && "
                               "window.__vleo.track.length > 0")
        # an alarm raised 10 times shows once, with count 10
        fsw.script = [200.0, 60.0] * 10
        page.wait_for_selector("#alarms li[data-channel='power.solar_W'][data-count='10']")
        assert page.locator("#alarms li[data-channel='power.solar_W']").count() == 1
        assert "\u00d710" in page.inner_text("#alarms li[data-channel='power.solar_W']")
        alarm_events = page.locator("#events li.kind-alarm").count()
        assert alarm_events == 1
        # events filter: severity CRITICAL and worse hides the INFO events
        page.select_option("#ev-severity", "2")
        assert page.locator("#events li:not([hidden])").count() == alarm_events
        page.select_option("#ev-severity", "7")
        # trip the limit again and acknowledge the alarm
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
        # a confirmed hazardous command and its outcome from the FSW
        page.fill("#cmd-params input[name='voltage_V']", "1800")
        page.click("#cmd-send")
        page.wait_for_selector("#confirm:not([hidden])")
        page.click("#confirm-yes")
        page.wait_for_selector("#cmd-history tr[data-status='executed']")
        assert [c.name for c in fsw.commands] == ["SET_VOLTAGE"]
        assert fsw.commands[0].args == {"voltage_V": 1800.0}
        assert "SET_VOLTAGE done" in page.inner_text("#cmd-history")
        fsw.solar_W = 60.0
        page.wait_for_timeout(1500)
        ARTIFACTS.mkdir(exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "console.png"), full_page=True)
        assert (ARTIFACTS / "console.png").stat().st_size > 10_000
        # at 1400 px the telemetry table's age column is inside its panel (not clipped)
        page.set_viewport_size({"width": 1400, "height": 900})
        page.wait_for_timeout(500)
        age = page.locator("#values thead th").last.bounding_box()
        panel = page.locator("#values-panel").bounding_box()
        assert age["x"] + age["width"] <= panel["x"] + panel["width"] + 0.5
        outcome = page.locator("#cmd-history thead th").last.bounding_box()
        side = page.locator("#command-panel").bounding_box()
        assert outcome["x"] + outcome["width"] <= side["x"] + side["width"] + 0.5
        page.screenshot(path=str(ARTIFACTS / "console_1400.png"))
        # /engineering?token= signs in and lands on the engineering page
        page.context.clear_cookies()
        page.goto(ground.base_url + "/engineering?token=" + ground.token)
        page.wait_for_selector("#fault-form")
        assert page.url.endswith("/engineering")
        page.screenshot(path=str(ARTIFACTS / "engineering.png"), full_page=True)
    finally:
        fsw.stop.set()
        fsw.join(5)
        link.close()
