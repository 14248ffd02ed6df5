"""CspNode on real python-can virtual buses (in-process, but the real python-can stack)."""

from __future__ import annotations

import itertools
import os
from collections.abc import Iterator

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.csp.cfp import cfp1_fields, cfp2_fields
from drivers.csp.crc32c import crc32c
from drivers.csp.header import FLAG_CRC32, PRIO_HIGH
from drivers.csp.node import CspNode

_chan = itertools.count()


def cfp_dst(version: int, can_id: int) -> int:
    return cfp1_fields(can_id)[1] if version == 1 else cfp2_fields(can_id)[1]


@pytest.fixture
def buses() -> Iterator[tuple[can.BusABC, can.BusABC]]:
    ch = f"csp-node-{os.getpid()}-{next(_chan)}"
    a = can.Bus(interface="virtual", channel=ch)
    b = can.Bus(interface="virtual", channel=ch)
    yield a, b
    a.shutdown()
    b.shutdown()


def drain(bus: can.BusABC) -> list[can.Message]:
    out = []
    msg = bus.recv(timeout=0.5)
    while msg is not None:
        out.append(msg)
        msg = bus.recv(timeout=0.05)
    return out


@pytest.mark.parametrize("version", [1, 2])
@pytest.mark.parametrize("crc", [False, True])
@pytest.mark.parametrize("size", [0, 1, 2, 4, 5, 9, 31, 200, 252])
def test_send_and_receive(buses: tuple[can.BusABC, can.BusABC], version: int, crc: bool,
                          size: int) -> None:
    a, b = buses
    tx = CspNode(a, 5, version=version, crc=crc)
    rx = CspNode(b, 12, version=version, crc=crc)
    payload = bytes((i * 7) & 0xFF for i in range(size))
    if crc and size == 0:
        # the CRC32-C of nothing is 0: an empty CRC packet is what a truncation looks
        # like, so it is refused on both sides (drivers/csp/node.py check_crc)
        with pytest.raises(ValueError, match="empty packet cannot carry a CRC32"):
            tx.send(12, 7, payload, sport=33, prio=PRIO_HIGH)
        return
    n = tx.send(12, 7, payload, sport=33, prio=PRIO_HIGH)
    frames = drain(b)
    assert len(frames) == n
    assert all(f.is_extended_id and f.arbitration_id < (1 << 29) and f.dlc <= 8 for f in frames)
    got = [p for f in frames for p in rx.feed(f, 1000)]
    assert len(got) == 1
    p = got[0]
    assert (p.src, p.dst, p.dport, p.sport, p.prio, p.payload) == (5, 12, 7, 33, 1, payload)
    assert bool(p.header.flags & FLAG_CRC32) == crc
    assert rx.rejects.total == 0


def test_frame_count_v1(buses: tuple[can.BusABC, can.BusABC]) -> None:
    # CFP 1.x: ceil((len + 6) / 8) frames
    a, _ = buses
    node = CspNode(a, 1)
    for size in (0, 2, 3, 10, 11, 100):
        assert len(node.frames_for(2, 7, bytes(size))) == max(1, -(-(size + 6) // 8))


def test_crc_on_the_wire_is_crc32c_big_endian(buses: tuple[can.BusABC, can.BusABC]) -> None:
    a, _ = buses
    node = CspNode(a, 1, crc=True)
    frames = node.frames_for(2, 7, b"123456789")
    body = b"".join(bytes(f.data) for f in frames)[6:]
    assert body == b"123456789" + bytes.fromhex("E3069283")


def test_ident_increments_and_wraps(buses: tuple[can.BusABC, can.BusABC]) -> None:
    a, _ = buses
    node = CspNode(a, 1)
    ids = [node.frames_for(2, 7, b"x")[0].arbitration_id & 0x3FF for _ in range(1026)]
    assert ids[:3] == [0, 1, 2] and ids[1023] == 1023 and ids[1024] == 0


def test_ignores_other_destinations_and_accepts_broadcast(
    buses: tuple[can.BusABC, can.BusABC],
) -> None:
    a, b = buses
    tx = CspNode(a, 5)
    rx = CspNode(b, 12)
    tx.send(13, 7, b"not for you")
    tx.send(31, 7, b"for all")
    got = [p for f in drain(b) for p in rx.feed(f, 0)]
    assert [p.payload for p in got] == [b"for all"]
    assert rx.rejects.total == 0


def test_promiscuous_sees_everything(buses: tuple[can.BusABC, can.BusABC]) -> None:
    a, b = buses
    tx = CspNode(a, 5, version=2)
    spy = CspNode(b, 20, version=2, promiscuous=True)
    tx.send(13, 7, b"one")
    tx.send(14, 8, b"two")
    assert [p.payload for f in drain(b) for p in spy.feed(f, 0)] == [b"one", b"two"]


def test_corrupted_crc_is_counted(buses: tuple[can.BusABC, can.BusABC]) -> None:
    a, _ = buses
    tx = CspNode(a, 5, crc=True)
    rx = CspNode(a, 12, crc=True, name="rx")
    frames = tx.frames_for(12, 7, b"hello world")
    last = frames[-1]
    bad = bytearray(last.data)
    bad[-1] ^= 0x01
    frames[-1] = can.Message(arbitration_id=last.arbitration_id, data=bytes(bad),
                             is_extended_id=True)
    assert [p for f in frames for p in rx.feed(f, 0)] == []
    assert rx.rejects.get("rx", "crc") == 1


def test_crc_required_but_absent(buses: tuple[can.BusABC, can.BusABC]) -> None:
    a, _ = buses
    tx = CspNode(a, 5, crc=False)
    rx = CspNode(a, 12, crc=True, name="rx")
    assert [p for f in tx.frames_for(12, 7, b"abc") for p in rx.feed(f, 0)] == []
    assert rx.rejects.get("rx", "crc") == 1
    # a CRC-less receiver still verifies packets that carry the CRC flag
    tx2 = CspNode(a, 6, crc=True)
    rx2 = CspNode(a, 12, crc=False)
    got = [p for f in tx2.frames_for(12, 7, b"abc") for p in rx2.feed(f, 0)]
    assert [p.payload for p in got] == [b"abc"]
    assert crc32c(b"abc") != 0


def test_standard_id_frames_are_rejected(buses: tuple[can.BusABC, can.BusABC]) -> None:
    a, _ = buses
    rx = CspNode(a, 12, name="rx")
    rx.feed(can.Message(arbitration_id=0x123, data=b"\x00" * 8, is_extended_id=False), 0)
    assert rx.rejects.get("rx", "address") == 1


def test_timeout_through_feed_and_expire(buses: tuple[can.BusABC, can.BusABC]) -> None:
    a, _ = buses
    tx = CspNode(a, 5)
    rx = CspNode(a, 12, name="rx", timeout_ns=2_000_000)
    frames = tx.frames_for(12, 7, bytes(50))
    rx.feed(frames[0], 0)
    assert rx.pending == 1
    assert rx.expire(2_000_001) == 1
    assert rx.rejects.get("rx", "timeout") == 1
    # expire also runs inside feed: a stale half-packet is dropped when traffic goes on
    rx.feed(frames[0], 3_000_000)
    rx.feed(tx.frames_for(12, 7, b"x")[0], 6_000_000)
    assert rx.rejects.get("rx", "timeout") == 2


def test_poll_reads_the_bus(buses: tuple[can.BusABC, can.BusABC]) -> None:
    a, b = buses
    tx = CspNode(a, 5)
    rx = CspNode(b, 12)
    tx.send(12, 9, bytes(range(33)))
    got = rx.poll(0, timeout_s=0.5)
    assert len(got) == 1 and got[0].payload == bytes(range(33))


@pytest.mark.parametrize("bad", [-1, 31, 32, True])
def test_bad_address(buses: tuple[can.BusABC, can.BusABC], bad: int) -> None:
    with pytest.raises(ValueError, match="address"):
        CspNode(buses[0], bad)


@given(frames=st.lists(
    st.tuples(st.integers(0, (1 << 29) - 1), st.binary(max_size=8), st.booleans()), max_size=60))
@settings(max_examples=60, deadline=None)
def test_fuzz_node_counts_and_never_raises(frames: list[tuple[int, bytes, bool]]) -> None:
    with can.Bus(interface="virtual", channel=f"fuzz-{os.getpid()}") as bus:
        for version in (1, 2):
            node = CspNode(bus, 12, version=version, crc=True, promiscuous=True, name="n")
            for t, (cid, data, ext) in enumerate(frames):
                if not ext:
                    cid &= 0x7FF
                node.feed(can.Message(arbitration_id=cid, data=data, is_extended_id=ext), t)
            node.expire(10**15)
            assert node.pending == 0


@pytest.mark.parametrize("version", [1, 2])
@given(payload=st.binary(min_size=1, max_size=120), which=st.integers(0, 10**6),
       bit=st.integers(0, 29 + 64 - 1))
@settings(max_examples=150, deadline=None)
def test_fuzz_single_bit_flip_is_detected(version: int, payload: bytes, which: int,
                                          bit: int) -> None:
    # With CRC32-C on, one flipped bit anywhere (identifier or data) either leaves the
    # payload intact (a header bit) or is counted as a reject; it never delivers bad data.
    with can.Bus(interface="virtual", channel=f"flip-{os.getpid()}") as bus:
        tx = CspNode(bus, 5, version=version, crc=True)
        rx = CspNode(bus, 12, version=version, crc=True, name="rx")
        frames = tx.frames_for(12, 7, payload)
        k = which % len(frames)
        f = frames[k]
        cid, data = f.arbitration_id, bytearray(f.data)
        if bit < 29:
            cid ^= 1 << bit
        elif (bit - 29) // 8 < len(data):
            data[(bit - 29) // 8] ^= 1 << ((bit - 29) % 8)
        else:
            cid ^= 1 << (bit % 29)
        frames[k] = can.Message(arbitration_id=cid, data=bytes(data), is_extended_id=True)
        got = [p for fr in frames for p in rx.feed(fr, 0)]
        rx.expire(10**12)
        assert all(p.payload == payload for p in got)
        # nothing delivered and nothing counted only if the flip moved the frame to
        # another destination (then it is someone else's frame, filtered silently)
        assert len(got) == 1 or rx.rejects.total >= 1 or cfp_dst(version, cid) != 12


@pytest.mark.parametrize("version", [1, 2])
def test_raw_frames_and_raw_feed_match_the_message_path(version: int) -> None:
    """raw_frames_for / feed_raw (the link layer's path without can.Message objects) give
    the frames and packets of frames_for / feed, and refuse the same frames."""
    class Sink:
        def __init__(self) -> None:
            self.sent: list[tuple[int, bytes]] = []

        def send_raw(self, can_id: int, data: bytes) -> None:
            self.sent.append((can_id, data))

    sink = Sink()
    tx = CspNode(sink, 5, version)  # type: ignore[arg-type]
    ref = CspNode(sink, 5, version)  # type: ignore[arg-type]
    payload = bytes(range(100))
    assert tx.send(1, 10, payload, sport=3) == len(sink.sent) > 1  # through send_raw
    msgs = ref.frames_for(1, 10, payload, sport=3)
    assert [(m.arbitration_id, bytes(m.data)) for m in msgs] == sink.sent
    rx_msg, rx_raw = CspNode(sink, 1, version), CspNode(sink, 1, version)  # type: ignore[arg-type]
    got_msg = [p for m in msgs for p in rx_msg.feed(m, 0)]
    got_raw = [p for cid, d in sink.sent for p in rx_raw.feed_raw(cid, 1, d, 0)]
    assert [p.payload for p in got_raw] == [p.payload for p in got_msg] == [payload]
    assert got_raw[0].header == got_msg[0].header
    assert rx_raw.feed_raw(sink.sent[0][0], 0, sink.sent[0][1], 0) == []  # standard id
    assert rx_raw.feed_raw(sink.sent[0][0], 1 | 2, b"", 0) == []  # remote frame
    assert rx_raw.feed_raw(sink.sent[0][0], 1 | 8, bytes(12), 0) == []  # FD, too long
    assert dict(rx_raw.rejects.as_pairs()) == {f"{rx_raw.name}/address": 1,
                                                f"{rx_raw.name}/length": 1}
