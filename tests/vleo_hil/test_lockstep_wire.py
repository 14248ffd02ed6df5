"""vleo_hil.lockstep_wire: the tick and ack layout, against bytes built by hand from the
documented table; round trips; every malformed input a WireError with its reason; the
Zenoh transports skip and count malformed ticks and acks (real sessions via a router)."""

from __future__ import annotations

import dataclasses
import random
import struct
import threading

import numpy as np
import pytest
import zenoh

from vleo_hil import lockstep_wire as w
from vleo_hil.lockstep import ACK_KEY, TICK_KEY, FollowerTransport, LeaderTransport
from vleo_hil.messages import ClockAck, ClockTick, MessageError
from vleo_hil.zenoh_session import ZenohSettings, free_tcp_port, loopback_endpoint, open_session


def by_hand(kind: int, flags: int, seq: int, t_ns: int, cycle_ns: int,
            counts: list[tuple[str, int]]) -> bytes:
    """The layout of the module docstring's table, written out field by field."""
    names = b"".join(bytes([len(n)]) + n.encode("ascii") for n, _ in counts)
    out = bytes([1, kind, flags, len(counts)]) + len(names).to_bytes(2, "little")
    for v in (seq, t_ns, cycle_ns):
        out += v.to_bytes(8, "little", signed=True)
    out += names
    for _, c in counts:
        out += c.to_bytes(8, "little", signed=True)
    return out


def test_tick_and_ack_bytes_are_the_documented_layout() -> None:
    tick = w.encode_tick(7, 700_000_000, {"can0": 12, "gps": 3}, final=True)
    assert tick == by_hand(1, 1, 7, 700_000_000, 0, [("can0", 12), ("gps", 3)])
    assert len(tick) == 30 + (1 + 4 + 1 + 3) + 2 * 8
    ack = w.encode_ack(7, 700_000_000, {"gps": 1, "can0": 40}, 123_456)
    # links in sorted order whatever the dict's order: the bytes depend on the counts only
    assert ack == by_hand(2, 0, 7, 700_000_000, 123_456, [("can0", 40), ("gps", 1)])
    assert w.encode_tick(0, 0, {}, False) == by_hand(1, 0, 0, 0, 0, [])


def test_the_wire_fields_are_the_schemas() -> None:
    """One schema: the tick and ack carry the fields of messages.ClockTick / ClockAck."""
    assert set(w.Tick._fields) == {f.name for f in dataclasses.fields(ClockTick)}
    assert set(w.Ack._fields) == {f.name for f in dataclasses.fields(ClockAck)}


def test_round_trips_and_the_header_alone() -> None:
    rng = random.Random(3)
    for _ in range(500):
        counts = {f"link{i}": rng.randrange(0, 1 << 63) for i in range(rng.randrange(0, 6))}
        seq, t_ns, final = rng.randrange(0, 1 << 40), rng.randrange(0, 1 << 62), rng.random() < .5
        raw = w.encode_tick(seq, t_ns, counts, final)
        assert w.decode_tick(raw) == (seq, t_ns, counts, final)
        h = w.read_header(raw)
        assert (h.kind, h.seq, h.t_ns, h.final) == (w.KIND_TICK, seq, t_ns, final)
        cyc = rng.randrange(0, 1 << 40)
        raw = w.encode_ack(seq, t_ns, counts, cyc)
        assert w.decode_ack(raw) == (seq, t_ns, counts, cyc)
        assert w.read_header(raw)[:4] == (w.KIND_ACK, seq, t_ns, cyc)
    # numpy integers are integers
    assert w.decode_ack(w.encode_ack(np.int64(2), 5, {"a": np.int32(4)}, 0)).tx_counts == {"a": 4}


GOOD = w.encode_tick(5, 500_000_000, {"can0": 12, "gps": 3}, False)


def _patched(offset: int, fmt: str, value: int) -> bytes:
    raw = bytearray(GOOD)
    struct.pack_into(fmt, raw, offset, value)
    return bytes(raw)


@pytest.mark.parametrize(("raw", "reason", "text"), [
    (b"", "length", "0 bytes"),
    (GOOD[:29], "length", "a header is 30"),
    (GOOD[:-1], "length", "the header says"),
    (GOOD + b"\0", "length", "the header says"),
    (_patched(0, "<B", 2), "version", "version 2"),
    (_patched(0, "<B", 0), "version", "version 0"),
    (_patched(1, "<B", 9), "kind", "unknown kind 9"),
    (_patched(1, "<B", 2), "kind", "expected a tick"),
    (_patched(2, "<B", 0x02), "flags", "unknown flags 0x02"),
    (_patched(6, "<q", -1), "range", "negative"),
    (_patched(14, "<q", -5), "range", "negative"),
    (_patched(22, "<q", 10), "range", "a tick with cycle_ns"),
    (_patched(3, "<B", 1), "length", "the header says"),
    (_patched(30, "<B", 0), "names", "bad length 0"),
    (_patched(31, "<B", 0xC3), "names", "not ASCII"),
    (_patched(30 + 9 + 8, "<q", -3), "range", "negative frame count"),
    (by_hand(1, 0, 1, 1, 0, [("a", 1), ("a", 2)]), "names", "named twice"),
    (b"{\"type\":\"ClockTick\",\"t_ns\":0,\"seq\":0,\"tx_counts\":[],\"final\":false}",
     "version", "version 123"),
])
def test_a_malformed_tick_is_a_wire_error_with_its_reason(raw: bytes, reason: str,
                                                          text: str) -> None:
    with pytest.raises(w.WireError, match=text) as exc:
        w.decode_tick(raw)
    assert exc.value.reason == reason
    assert isinstance(exc.value, MessageError)


def test_an_ack_with_flags_or_a_tick_read_as_ack_is_refused() -> None:
    ack = bytearray(w.encode_ack(1, 2, {}, 3))
    ack[2] = 1
    with pytest.raises(w.WireError, match="flags"):
        w.decode_ack(bytes(ack))
    with pytest.raises(w.WireError, match="expected an ack"):
        w.decode_ack(GOOD)


@pytest.mark.parametrize(("args", "text"), [
    ((-1, 0, {}, False), "seq must be an integer"),
    ((0, -1, {}, False), "t_ns must be"),
    ((0, 1 << 63, {}, False), "t_ns must be"),
    ((0, 0.5, {}, False), "t_ns must be"),
    ((0, float("nan"), {}, False), "t_ns must be"),
    ((True, 0, {}, False), "seq must be"),
    ((0, 0, {"can0": float("inf")}, False), "tx_counts\\['can0'\\]"),
    ((0, 0, {"can0": -1}, False), "tx_counts"),
    ((0, 0, {"": 1}, False), "link name"),
    ((0, 0, {"cän": 1}, False), "link name"),
    ((0, 0, {"x" * 256: 1}, False), "link name"),
    ((0, 0, {1: 1, "a": 2}, False), "link names must be strings"),
    ((0, 0, [("a", 1)], False), "must be a dict"),
    ((0, 0, {}, 1), "final must be a bool"),
    ((0, 0, {f"l{i}": 0 for i in range(256)}, False), "256 links"),
])
def test_what_has_no_wire_form_is_refused_when_encoding(args: tuple, text: str) -> None:
    with pytest.raises(w.WireError, match=text) as exc:
        w.encode_tick(*args)
    assert exc.value.reason == "encode"
    with pytest.raises(w.WireError, match="cycle_ns must be"):
        w.encode_ack(0, 0, {}, float("nan"))  # type: ignore[arg-type]


def test_random_and_mutated_bytes_never_raise_anything_but_a_wire_error() -> None:
    rng = random.Random(11)
    accepted = 0
    for i in range(20_000):
        if i % 2:
            raw = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 80)))
        else:  # a good message with a few bytes changed, cut or extended
            b = bytearray(GOOD if i % 4 else w.encode_ack(3, 4, {"can0": 9}, 5))
            for _ in range(rng.randrange(1, 4)):
                b[rng.randrange(len(b))] = rng.randrange(256)
            raw = bytes(b[:rng.randrange(len(b) + 1)] if rng.random() < .2 else b)
        for fn in (w.decode_tick, w.decode_ack, w.read_header):
            try:
                fn(raw)
                accepted += 1
            except w.WireError:
                pass
    assert accepted > 0  # some mutations (of a count, say) are still well-formed
    assert len(w._NAMES_CACHE) <= 64  # junk does not grow the names cache without end


def _reliable(session: zenoh.Session, key: str) -> zenoh.Publisher:
    return session.declare_publisher(key, reliability=zenoh.Reliability.RELIABLE,
                                     congestion_control=zenoh.CongestionControl.BLOCK)


def test_zenoh_transports_skip_and_count_malformed_ticks_and_acks() -> None:
    """Real sessions through a router: junk on the tick and ack keys is counted by reason
    and skipped; the good tick and ack behind it (same publisher: in order) arrive."""
    ep = loopback_endpoint(free_tcp_port())
    router = open_session(ZenohSettings("router", (), (ep,)))
    fsw_s = open_session(ZenohSettings("client", (ep,)))
    sim_s = open_session(ZenohSettings("client", (ep,)))
    other = open_session(ZenohSettings("client", (ep,)))
    fol, lead = FollowerTransport(fsw_s), LeaderTransport(sim_s)
    tick_pub, ack_pub = _reliable(other, TICK_KEY), _reliable(other, ACK_KEY)
    try:
        # until the routes stand: a first tick and ack get through (bounded)
        for _ in range(400):
            tick_pub.put(w.encode_tick(1, 100, {}, False))
            if fol.wait_tick(0.05) is not None:
                break
        else:
            pytest.fail("no tick through the router in 20 s")
        for _ in range(400):
            ack_pub.put(w.encode_ack(1, 100, {}, 0))
            if lead.wait_ack(0.05) is not None:
                break
        else:
            pytest.fail("no ack through the router in 20 s")
        for raw in (b"", GOOD[:10], _patched(0, "<B", 7), b"{\"type\": \"ClockTick\"}"):
            tick_pub.put(raw)
            ack_pub.put(raw)
        tick_pub.put(GOOD)
        ack_pub.put(w.encode_ack(5, 500_000_000, {"can0": 4}, 99))
        assert fol.wait_tick(10.0) == (5, 500_000_000, {"can0": 12, "gps": 3}, False)
        assert fol.rejects == {"length": 3, "version": 1}
        for _ in range(400):  # the handshake's extra acks come first
            got = lead.wait_ack(10.0)
            if got is None or got[0] == 5:
                break
        assert got == (5, {"can0": 4}, 99)
        assert lead.rejects == {"length": 3, "version": 1}
        assert not fol.tick_waiting()
        tick_pub.put(GOOD)  # a repeated tick: waiting, then skipped
        for _ in range(400):
            if fol.tick_waiting():
                break
            threading.Event().wait(0.01)
        assert fol.tick_waiting()
        assert fol.wait_tick(0.2) is None
    finally:
        for p in (tick_pub, ack_pub):
            p.undeclare()
        fol.close()
        lead.close()
        for s in (other, sim_s, fsw_s, router):
            s.close()
