"""One link contract, run on every backend of the registry (drivers.links.BACKENDS).

Each case opens both sides of one bus of a one-device harness through ``open_links``
(the registry, as the FSW does) and, for the simulator's side, either the registry's
link or the simulator's fault-wrapped one with no fault active (what the simulator
opens): CAN on python-can's ``virtual`` bus and on the Zenoh-carried bus, the Zenoh
link, and UARTs on a pty and on Zenoh. The contract is what the lockstep barrier
relies on: packets arrive intact and in order both ways, the sender's ``tx_count`` is
what the receiver counts once ``wait_rx`` returns, a missing frame is a ``LinkError``
naming the link, a stop request ends the wait, and the flight side carries no fault
hooks.
"""

from __future__ import annotations

import itertools
import threading
from collections.abc import Iterator
from dataclasses import dataclass

import pytest

import drivers.links as links_mod
from drivers.errors import RejectCounters
from drivers.links import BACKENDS, Link, LinkError, backend, open_links, register_backend
from sim_server.faults import FaultSchedule, FaultState
from sim_server.link_faults import fault_backends
from vleo_hil.clock import StopRequested
from vleo_hil.harness import Harness, parse_harness
from vleo_hil.zenoh_session import (
    ZenohSettings,
    close_shared,
    free_tcp_port,
    loopback_endpoint,
    open_session,
)

_channels = itertools.count()

#: (case id, bus table, device kind, address or None)
CASES = [
    ("can-virtual", 'type = "can"\ninterface = "virtual"\nchannel = "ct{n}"', "gsw600", 21),
    ("can-zenoh", 'type = "can"\ninterface = "zenoh"\nchannel = "ct{n}"', "gsw600", 21),
    ("zenoh", 'type = "zenoh"', "gsw600", None),
    ("uart-pty", 'type = "uart"\ninterface = "pty"\nbaud = 115200', "twinkle", None),
    ("uart-zenoh", 'type = "uart"\ninterface = "zenoh"\nbaud = 115200', "twinkle", None),
]


def harness_for(bus: str, kind: str, address: int | None) -> Harness:
    addr = f"address = {address}\n" if address is not None else ""
    return parse_harness(
        '[run]\nepoch_utc = "2012-04-18T00:00:00Z"\nstep_s = 0.1\nseed = 1\n'
        f"[buses.b]\n{bus.format(n=next(_channels))}\n"
        f'[devices.d]\nkind = "{kind}"\nbus = "b"\n{addr}rate_Hz = 10.0\n', "contract.toml")


@dataclass
class Pair:
    harness: Harness
    dev: Link
    fsw: Link
    uart: bool

    def step(self, now_ns: int) -> None:
        """The simulator's half of a tick: release paced bytes, put frames on the wire."""
        self.dev.advance(now_ns, flush=True)
        self.dev.flush()
        self.fsw.flush()


@pytest.fixture(params=[(c, sim) for c in CASES for sim in ("plain", "faulted")],
                ids=lambda p: f"{p[0][0]}-{p[1]}")
def pair(request: pytest.FixtureRequest) -> Iterator[Pair]:
    (case, bus, kind, address), sim = request.param
    h = harness_for(bus, kind, address)
    ep = loopback_endpoint(free_tcp_port())
    router = open_session(ZenohSettings("router", (), (ep,)))  # the run's router
    settings = ZenohSettings().with_endpoint(ep, listen=False)
    wrap = (fault_backends(FaultState.from_schedule(FaultSchedule(), seed=1), h.step_ns)
            if sim == "faulted" else None)
    dev = open_links(h, "device", settings, RejectCounters(), backends=wrap)["b"]
    fsw = open_links(h, "fsw", settings, RejectCounters())["b"]
    p = Pair(h, dev, fsw, case.startswith("uart"))
    try:
        yield p
    finally:
        fsw.close()
        dev.close()
        close_shared()
        router.close()


def connect(p: Pair, d_port: object, f_port: object) -> None:
    """Both directions once, bounded, instead of a sleep: a subscription on a fresh Zenoh
    session may not be in place at once; a message is sent again until it is seen."""
    for src, dst, port in ((p.dev, p.fsw, d_port), (p.fsw, p.dev, f_port)):
        for attempt in range(100):
            port.send(b"hello", 1)  # type: ignore[attr-defined]
            p.step(attempt)
            if dst.pump(attempt, timeout_s=0.1):
                break
        else:
            raise AssertionError(f"{src.name}: the other side never heard it")
    for link in (p.dev, p.fsw):
        link.pump(0, timeout_s=0.05)
        for port in link.ports.values():
            port.receive()


def open_ports(p: Pair) -> tuple[object, object]:
    d = p.harness.devices["d"]
    d_port, f_port = p.dev.port(d), p.fsw.port(d)
    connect(p, d_port, f_port)
    return d_port, f_port


def test_packets_arrive_intact_and_in_order_both_ways(pair: Pair) -> None:
    d_port, f_port = open_ports(pair)
    payloads = [bytes([i]) * (1 + 7 * i) for i in range(12)]  # 1..78 bytes: CSP fragments
    for direction, (src, dst, port) in enumerate(((pair.dev, pair.fsw, d_port),
                                                  (pair.fsw, pair.dev, f_port))):
        for pl in payloads:
            port.send(pl, 5)  # type: ignore[attr-defined]
        pair.step(10**9 * (direction + 1))
        dst.wait_rx(src.tx_count, 10**9, timeout_s=10.0)
        got = dst.ports["d"].receive()
        assert [g.payload for g in got] == payloads
        # a UART has no ports: what it carries comes out on UART_PORT, which is 0
        assert {g.port for g in got} == ({0} if pair.uart else {5})
        assert all(g.src == "d" for g in got)


def test_barrier_counts_match_and_a_missing_frame_names_the_link(pair: Pair) -> None:
    d_port, _ = open_ports(pair)
    d_port.send(b"sample", 7)  # type: ignore[attr-defined]
    pair.step(2 * 10**9)
    sent = pair.dev.tx_count
    assert sent > 0
    pair.fsw.wait_rx(sent, 2 * 10**9, timeout_s=10.0)
    assert pair.fsw.rx_count == sent  # exactly what was sent, nothing more
    with pytest.raises(LinkError, match=r"link b: 1 frame\(s\) missing"):
        pair.fsw.wait_rx(sent + 1, 2 * 10**9, timeout_s=0.3)


def test_a_stop_request_ends_the_barrier_wait(pair: Pair) -> None:
    open_ports(pair)
    stop = threading.Event()
    stop.set()
    pair.fsw.stop_event = stop
    with pytest.raises(StopRequested):
        pair.fsw.wait_rx(pair.fsw.rx_count + 1, 0, timeout_s=30.0)


def test_flight_side_links_carry_no_fault_hooks(pair: Pair) -> None:
    for attr in ("faults", "fault_model", "fault_counts", "attach", "attach_faults"):
        assert not hasattr(pair.fsw, attr), attr
    assert type(pair.fsw) is backend(pair.harness.buses["b"].type)


def test_registry_chooses_by_configuration_and_rejects_the_unknown(
        monkeypatch: pytest.MonkeyPatch) -> None:
    assert set(BACKENDS) == {"can", "zenoh", "uart"}
    for bus_type in BACKENDS:
        assert issubclass(backend(bus_type), Link)
    with pytest.raises(LinkError, match=r"bus type 'spacewire' is not supported \(have: can"):
        backend("spacewire")
    monkeypatch.setattr(links_mod, "BACKENDS", dict(BACKENDS))
    register_backend("spacewire", "drivers.zenoh_link:ZenohLink")
    assert backend("spacewire").__name__ == "ZenohLink"
    register_backend("bogus", "drivers.links:LinkError")
    with pytest.raises(LinkError, match="is not a Link class"):
        backend("bogus")
    with pytest.raises(ValueError, match="module:Class"):
        register_backend("x", "drivers.links.Link")


def test_the_simulator_side_alone_takes_fault_hooks() -> None:
    h = harness_for(CASES[0][1], "gsw600", 21)
    settings = ZenohSettings().with_endpoint(loopback_endpoint(free_tcp_port()), listen=True)
    wrap = fault_backends(FaultState.from_schedule(FaultSchedule(), seed=1), h.step_ns)
    with pytest.raises(LinkError, match="faults act on the simulator side only"):
        open_links(h, "fsw", settings, RejectCounters(), backends=wrap)


def test_a_ticks_zenoh_messages_travel_as_one_sample() -> None:
    """The Zenoh link batches as the CAN bus does: the messages of a tick (between two
    flushes) are one sample per device and direction; a sample cut short is one reject."""
    h = harness_for(CASES[2][1], "gsw600", None)
    ep = loopback_endpoint(free_tcp_port())
    router = open_session(ZenohSettings("router", (), (ep,)))
    watcher = open_session(ZenohSettings("client", (ep,)))
    settings = ZenohSettings().with_endpoint(ep, listen=False)
    samples: list[bytes] = []  # the watcher's copies of the tick's sample(s)
    seen = threading.Event()

    def on(s: object) -> None:
        raw = bytes(s.payload)  # type: ignore[attr-defined]
        if len(raw) >= 2 + 1 + 30:  # not the 8-byte hellos of open_ports
            samples.append(raw)
            seen.set()

    sub = watcher.declare_subscriber("vleo/link/b/d/up", on)
    dev = open_links(h, "device", settings, RejectCounters())["b"]
    fsw = open_links(h, "fsw", settings, RejectCounters())["b"]
    try:
        p = Pair(h, dev, fsw, False)
        d_port, _ = open_ports(p)
        for k in range(20):
            d_port.send(bytes([k]) * 30, 3)  # type: ignore[attr-defined]
        assert dev.tx_count - fsw.rx_count == 20  # counted as messages, not yet sent
        p.step(10**9)
        fsw.wait_rx(dev.tx_count, 10**9, timeout_s=10.0)
        assert [g.payload[0] for g in fsw.ports["d"].receive()] == list(range(20))
        assert seen.wait(10.0)
        assert len(samples[0]) == 20 * (2 + 1 + 30)  # all twenty in the first sample
        assert len(samples) == 1
        rx = fsw.rx_count
        fsw._queue.put(("d", samples[-1][:-5]))  # type: ignore[attr-defined]
        assert fsw.pump(0) == 0 and fsw.rx_count == rx
        assert dict(fsw.rejects.as_pairs()) == {"b.zenoh/length": 1}
    finally:
        sub.undeclare()
        fsw.close()
        dev.close()
        close_shared()
        watcher.close()
        router.close()
