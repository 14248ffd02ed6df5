"""Bus faults on a real Zenoh-carried CAN bus: what the far node receives.

The simulator side sends each tick's frames through :class:`BusFaults` onto a
:class:`drivers.can.zenoh_bus.ZenohCanBus`; the flight-software side is a second bus
instance on the same channel behind a real Zenoh router. Reference: the frames the
far node receives are exactly those the fault model let pass, in order (drop,
corrupt), at the tick their delay ends (delay), plus the babbling node's junk.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Iterator

import can
import pytest

from sim_server.faults import BusFaults, Fault, FaultState
from vleo_hil.zenoh_session import ZenohSettings, free_tcp_port, loopback_endpoint, open_session

STEP = 100_000_000
_ch = itertools.count()


@pytest.fixture
def pair() -> Iterator[tuple[can.BusABC, can.BusABC]]:
    ep = loopback_endpoint(free_tcp_port())
    router = open_session(ZenohSettings("router", (), (ep,)))
    ch = f"faults{next(_ch)}"
    sim = can.Bus(interface="zenoh", channel=ch, zenoh_endpoint=ep)
    fsw = can.Bus(interface="zenoh", channel=ch, zenoh_endpoint=ep)
    for _ in range(500):  # handshake, no sleep
        sim.send(can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False))
        if fsw.recv(0.02) is not None:
            break
    while fsw.recv(0.05) is not None:
        pass
    yield sim, fsw
    sim.shutdown()
    fsw.shutdown()
    router.close()


def _frames(k: int) -> list[can.Message]:
    return [can.Message(arbitration_id=0x100 + i, data=bytes([k & 0xFF, i, 0, 0, 0, 0, 0, 0]),
                        is_extended_id=True) for i in range(10)]


def _drain(bus: can.BusABC, n: int) -> list[can.Message]:
    got: list[can.Message] = []
    deadline = time.monotonic() + 20.0
    while len(got) < n and time.monotonic() < deadline:
        m = bus.recv(0.5)
        if m is not None:
            got.append(m)
    while (m := bus.recv(0.2)) is not None:  # nothing more than expected arrives
        got.append(m)
    return got


def test_drop_and_corrupt_reach_the_far_node_as_modelled(
        pair: tuple[can.BusABC, can.BusABC]) -> None:
    sim, fsw = pair
    st = FaultState([Fault.make("bus_drop", "can0", 1.0, 2.0, rate=0.3),
                     Fault.make("bus_corrupt", "can0", 2.0, 2.0, rate=0.5, bits=2)], seed=6)
    bf = BusFaults(st, "can0", STEP)
    expected: list[tuple[int, bytes]] = []
    flipped: list[int] = []
    for k in range(50):
        originals = {m.arbitration_id: m for m in _frames(k)}
        sent = bf.outgoing(k * STEP, list(originals.values()))
        expected += [(m.arbitration_id, bytes(m.data)) for m in sent]
        for m in sent:
            o = originals[m.arbitration_id]
            if m is not o:  # a corrupted copy: count its flipped bits
                flipped.append(sum((a ^ b).bit_count() for a, b in zip(m.data, o.data,
                                                                         strict=True)))
            sim.send(m)
    got = _drain(fsw, len(expected))
    assert [(m.arbitration_id, bytes(m.data)) for m in got] == expected
    # 10 ticks clean, 10 ticks drop only, 10 ticks drop + corrupt, 20 clean
    assert bf.counts["dropped"] > 0 and bf.counts["corrupted"] > 0
    assert len(expected) == 500 - bf.counts["dropped"]
    assert len(flipped) == bf.counts["corrupted"] and set(flipped) == {2}


def test_delay_and_babble(pair: tuple[can.BusABC, can.BusABC]) -> None:
    sim, fsw = pair
    st = FaultState([Fault.make("bus_delay", "can0", 0.0, 1.0, delay_s=0.3),
                     Fault.make("bus_babble", "can0", 1.0, 0.5, frames_per_s=40.0,
                                arbitration_id=0, extended=0)], seed=7)
    bf = BusFaults(st, "can0", STEP)
    ticks_of: dict[tuple[int, int], int] = {}
    for k in range(20):
        for m in bf.outgoing(k * STEP, _frames(k)):
            sim.send(m)
            if m.arbitration_id:
                ticks_of[(m.data[0], m.arbitration_id)] = k
    got = _drain(fsw, 200 + bf.counts["babbled"])
    babble = [m for m in got if m.arbitration_id == 0]
    assert len(babble) == bf.counts["babbled"] == 20  # 40/s for 0.5 s (4 per 0.1 s step)
    assert all(not m.is_extended_id and len(m.data) == 8 for m in babble)
    # frames sent in the first second (ticks 0..9) leave 3 ticks later; the rest on time
    assert all(ticks_of[(k, 0x100)] == (k + 3 if k < 10 else k) for k in range(20))
    assert bf.counts["delayed"] == 100 and len(got) - len(babble) == 200
