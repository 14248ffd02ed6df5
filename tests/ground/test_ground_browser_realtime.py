"""The console's real-time panel in headless Chromium: the FSW's real-time figures,
the verdict from their limits, and a real-time alarm that latches and counts instead of
re-firing (skipped with a reason where /usr/bin/chromium is absent)."""

from __future__ import annotations

import threading
import time
from typing import Any

import pytest

from vleo_hil import messages as m

pytestmark = pytest.mark.browser


class RealtimeFsw(threading.Thread):
    """A stand-in FSW on its disciplined clock: heartbeat, FswStatus and the real-time
    channels at 20 Hz of flight time; ``late_script`` values of fsw.cycle_late_ms go
    first, one per cycle, then 0.4 ms."""

    def __init__(self, link: Any) -> None:
        super().__init__(daemon=True)
        self.link = link
        self.realtime = False
        self.late_script: list[float] = []
        #: events sent from this thread (the link is not shared across threads): typed
        #: FswEvents (STATUSTEXT + VLEO_EVENT) or plain texts (STATUSTEXT only)
        self.events: list[Any] = []
        self.stop = threading.Event()

    def run(self) -> None:
        t, i = 0, 0
        while not self.stop.is_set():
            self.link.heartbeat(t, m.Mode.NOMINAL)
            self.link.publish(m.FswStatus(t, m.Mode.NOMINAL, i, 300_000, 0, (), 0))
            while self.events:
                ev = self.events.pop(0)
                if isinstance(ev, str):
                    self.link.event(ev)
                else:
                    self.link.fsw_event(ev)
            if self.realtime:
                late = self.late_script.pop(0) if self.late_script else 0.4
                for ch, v in (("fsw.clock_offset_ms", 0.3), ("fsw.cycle_late_ms", late),
                              ("fsw.overrun_pct", 0.1), ("fsw.clock_steps", 1.0),
                              ("fsw.time_holdover", 0.0)):
                    self.link.publish(m.TelemetryPoint(t, ch, v, i))
            t += 50_000_000
            i += 1
            time.sleep(0.05)


def _sign_in(page: Any, ground: Any) -> None:
    """Sign in with the ground's token and wait for the FSW's first values."""
    page.goto(ground.base_url + "/")
    page.fill("#token", ground.token)
    page.click("#signin")
    page.wait_for_selector("#values tr[data-channel='fsw.overruns']")


def test_realtime_panel_verdict_and_latched_alarm(ground: Any, page: Any) -> None:
    fsw = RealtimeFsw(ground.link())
    fsw.start()
    try:
        _sign_in(page, ground)
        # lockstep (no real-time channel yet): the panel says so
        assert page.inner_text("#rt-verdict").startswith("lockstep")
        # real time, a stalled second (cycle start 80 ms late: red) ten times over
        fsw.late_script = [80.0, 0.4] * 10
        fsw.realtime = True
        page.wait_for_selector("#alarms li[data-channel='fsw.cycle_late_ms'][data-count='10']")
        assert page.locator("#alarms li[data-channel='fsw.cycle_late_ms']").count() == 1
        assert page.locator("#events li.kind-alarm").count() == 1  # one event, not ten
        # back within limits: real time kept, figures shown; the alarm stays latched
        page.wait_for_selector("#rt-verdict.ok:has-text('real time kept')")
        assert page.inner_text("#rt dd[data-channel='fsw.clock_offset_ms']") == "0.3 ms"
        assert page.inner_text("#rt dd[data-channel='fsw.overruns']") == "0"
        assert page.locator("#alarms li[data-channel='fsw.cycle_late_ms']").count() == 1
        # a persistent violation turns the verdict and names the figure
        fsw.late_script = [80.0] * 1000
        page.wait_for_selector("#rt-verdict.bad:has-text('cycle start late')")
    finally:
        fsw.stop.set()
        fsw.join(5)


def test_a_typed_fsw_event_is_shown_once_with_its_fields(ground: Any, page: Any) -> None:
    """The FSW sends a typed event as STATUSTEXT chunks (stock tools) and VLEO_EVENT: the
    log shows it once, as the typed event; a plain STATUSTEXT is still shown."""
    from icd.events import event

    fsw = RealtimeFsw(ground.link())
    fsw.start()
    try:
        _sign_in(page, ground)
        ev = event("wheel_off_track", device="wheel2", dh_Nms=-5.17e-4, expected_Nms=4.89e-7,
                   dt_s=1.0)
        assert len(ev.text) > 100  # three STATUSTEXT chunks
        fsw.events += [ev, "operator note from a plain MAVLink sender"]
        page.wait_for_selector("#events li.kind-statustext:has-text('operator note')")
        shown = page.locator("#events li:has-text('wheel2 failed')")
        assert shown.count() == 1
        assert shown.get_attribute("data-kind") == "fsw_event"
        assert shown.get_attribute("data-name") == "wheel_off_track"
        assert shown.get_attribute("title") == ("wheel_off_track device=wheel2 dh_Nms=-0.000517 "
                                            "expected_Nms=4.89e-7 dt_s=1")
        assert page.locator("#events li.kind-statustext").count() == 1
    finally:
        fsw.stop.set()
        fsw.join(5)
    # the archive keeps both forms: the chunks as statustext and the typed event
    from ground.archive import Archive

    arch = Archive(f"sqlite:///{ground.archive_path}", read_only=True)
    try:
        kinds = [k for _t, _rx, k, _sev, _text in arch.events()]
    finally:
        arch.close()
    assert kinds.count("fsw_event") == 1 and kinds.count("statustext") == 3 + 1
