"""The console's engineering page: fault injection through the ground, end to end.

A real Zenoh router on a free loopback port, the simulator side (a FaultInjector polled
by a tick loop, as Simulator.run does) and the ground console (ConsoleServer with a
FaultDesk on the router). HTTP calls with the session token, then the page in headless
Chromium. No sleeps for synchronisation: the desk resends until the injector answers.
"""

from __future__ import annotations

import json
import threading
import urllib.error
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from ground.archive import Archive
from ground.console import ConsoleServer
from ground.engineering import FaultDesk
from ground.station import GroundStation
from sim_server.faults import FaultInjector, FaultState
from vleo_hil.harness import load_harness
from vleo_hil.zenoh_session import ZenohSettings, free_tcp_port, loopback_endpoint, open_session

STEP_NS = 100_000_000


@dataclass
class Bed:
    console: ConsoleServer
    station: GroundStation
    state: FaultState
    injector: FaultInjector

    def call(self, path: str, body: dict[str, Any] | None = None,
             token: str | None = "") -> tuple[int, dict[str, Any]]:
        url = self.console.url.split("/?token=")[0] + path
        req = urllib.request.Request(url, data=None if body is None else
                                     json.dumps(body).encode(),
                                     method="GET" if body is None else "POST")
        req.add_header("Content-Type", "application/json")
        tok = self.console.token if token == "" else token
        if tok is not None:
            req.add_header("Authorization", f"Bearer {tok}")
        try:
            with urllib.request.urlopen(req, timeout=20) as r:
                return r.status, json.loads(r.read())
        except urllib.error.HTTPError as e:
            return e.code, json.loads(e.read() or b"{}")


def _console(tmp: Path, endpoint: str | None) -> tuple[ConsoleServer, GroundStation]:
    st = GroundStation(Archive(f"sqlite:///{tmp / 'g.sqlite'}"), None, ("127.0.0.1", 9), None)
    desk = FaultDesk(endpoint, st, timeout_s=10.0)
    con = ConsoleServer(st, ("127.0.0.1", 0), faults=desk)
    con.start()
    return con, st


@pytest.fixture
def bed(tmp_path: Path) -> Iterator[Bed]:
    ep = loopback_endpoint(free_tcp_port())
    router = open_session(ZenohSettings("router", (), (ep,)))
    sim = open_session(ZenohSettings("client", (ep,)))
    state = FaultState(seed=1)
    inj = FaultInjector(sim, state, load_harness())
    stop = threading.Event()

    def loop() -> None:  # the simulator's tick loop
        tick = 0
        while not stop.wait(0.002):
            inj.poll(tick, tick * STEP_NS)
            tick += 1

    th = threading.Thread(target=loop, daemon=True)
    th.start()
    con, st = _console(tmp_path, ep)
    yield Bed(con, st, state, inj)
    con.shutdown()
    st.close()
    stop.set()
    th.join(5)
    inj.close()
    sim.close()
    router.close()


def test_inject_list_clear_through_the_console(bed: Bed) -> None:
    code, ans = bed.call("/api/faults/inject", {"kind": "bus_drop", "target": "can0",
                                                "duration_s": 5.0, "params": {"rate": 0.25},
                                                "fault_id": "drop1"})
    assert code == 200 and ans["ok"], ans
    (rec,) = bed.injector.log
    assert rec.fault is not None and rec.fault.fault_id == "drop1"
    assert dict(rec.fault.params) == {"rate": 0.25}
    assert rec.fault.start_ns == ans["t_ns"] == rec.tick * STEP_NS
    assert [f.fault_id for f in bed.state.faults] == ["drop1"]
    code, ans = bed.call("/api/faults")
    assert code == 200 and [f["fault_id"] for f in ans["faults"]] == ["drop1"]
    code, ans = bed.call("/api/faults/clear", {"fault_id": "drop1"})
    assert code == 200 and ans["cleared"] == ["drop1"]
    # the archive records who did what
    texts = [e["text"] for e in bed.station.events if e["kind"] == "fault"]
    assert any("bus_drop on can0: applied" in t and "drop1" in t for t in texts), texts
    assert any("clear drop1: applied" in t for t in texts), texts


def test_console_refuses_bad_requests_with_the_reason(bed: Bed) -> None:
    code, ans = bed.call("/api/faults/inject", {"kind": "st_blind", "target": "gyro"})
    assert code == 422 and "star_tracker" in ans["error"]
    code, ans = bed.call("/api/faults/inject", {"kind": "bus_drop", "target": "can0",
                                                "params": {"rate": 1.5}})
    assert code == 422 and "rate" in ans["error"]
    code, ans = bed.call("/api/faults/inject", {"kind": "bus_drop", "target": "can0",
                                                "duration_s": "long"})
    assert code == 422 and "duration_s" in ans["error"]
    assert bed.injector.log == [] or all(r.fault is None for r in bed.injector.log)
    assert bed.state.faults == ()
    # no token, no fault
    code, _ = bed.call("/api/faults/inject", {"kind": "bus_off", "target": "can0"}, token=None)
    assert code == 401
    code, _ = bed.call("/api/faults/inject", {"kind": "bus_off", "target": "can0"},
                       token="wrong")
    assert code == 401
    assert bed.state.faults == ()


def test_without_a_testbed_the_page_says_injection_is_off(tmp_path: Path) -> None:
    con, st = _console(tmp_path, None)
    try:
        b = Bed(con, st, FaultState(), None)  # type: ignore[arg-type]
        code, ans = b.call("/api/faults/kinds")
        assert code == 200 and ans["enabled"] is False
        assert {k["kind"] for k in ans["kinds"]} >= {"sensor_off", "bus_drop", "density_scale"}
        code, ans = b.call("/api/faults/inject", {"kind": "bus_off", "target": "can0"})
        assert code == 409 and "off" in ans["error"]
    finally:
        con.shutdown()
        st.close()


@pytest.mark.browser
def test_engineering_page_in_browser(bed: Bed, open_page: Any) -> None:
    page = open_page(1400, 900, timeout_ms=40_000)  # a loaded 2-core CI machine
    page.goto(bed.console.url)  # signs in, then the console
    page.click("#engineering-link")
    page.wait_for_selector("#fault-status.ok")
    page.select_option("#fault-kind", "gps_outage")
    page.fill("#fault-target", "gps")
    page.fill("#fault-duration", "600")
    page.fill("#fault-id", "gpsout")
    page.click("#fault-inject")
    page.wait_for_selector("#fault-result:has-text('injected gpsout at tick')")
    page.wait_for_selector("#fault-active tr[data-id='gpsout']")
    assert [f.fault_id for f in bed.state.faults] == ["gpsout"]
    f = bed.state.faults[0]
    assert (f.kind, f.target, f.duration_ns) == ("gps_outage", "gps", 600 * 10**9)
    # a refused request shows the simulator's reason
    page.select_option("#fault-kind", "st_blind")
    page.fill("#fault-target", "gyro")
    page.fill("#fault-id", "")
    page.click("#fault-inject")
    page.wait_for_selector("#fault-error:has-text('star_tracker')")
    page.click("#fault-active tr[data-id='gpsout'] button.fault-clear")
    page.wait_for_selector("#fault-active tr[data-id='gpsout']", state="detached")
    assert not bed.state.active_all(10**15)

