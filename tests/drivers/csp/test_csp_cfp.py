"""Reassembly of CFP 1.x and 2.x frames: round trips and every kind of bad frame."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.csp import cfp
from drivers.csp.header import CspHeader
from drivers.errors import RejectCounters


def header(version: int, src: int = 3, dst: int = 9) -> CspHeader:
    return CspHeader(2, src, dst, 7, 40, 0, version)


def fragments(version: int, h: CspHeader, data: bytes, n: int = 0) -> list[tuple[int, bytes]]:
    if version == 1:
        return cfp.fragment_v1(h, data, n)
    return cfp.fragment_v2(h, data, h.src, n)


@pytest.mark.parametrize("version", [1, 2])
@given(data=st.binary(max_size=256), ident=st.integers(0, 1023))
@settings(max_examples=60, deadline=None)
def test_roundtrip_any_length(version: int, data: bytes, ident: int) -> None:
    rc = RejectCounters()
    r = cfp.Reassembler(version, rc)
    h = header(version)
    frames = fragments(version, h, data, ident & (0x3FF if version == 1 else 3))
    out = [r.feed(i, d, 0) for i, d in frames]
    assert all(p is None for p in out[:-1])
    pkt = out[-1]
    assert pkt is not None and pkt.header == h and pkt.payload == data
    assert rc.total == 0 and r.pending == 0


@pytest.mark.parametrize("version", [1, 2])
def test_interleaved_packets_from_two_senders(version: int) -> None:
    rc = RejectCounters()
    r = cfp.Reassembler(version, rc)
    a = fragments(version, header(version, src=1), bytes(range(40)))
    b = fragments(version, header(version, src=2), bytes(range(100, 130)))
    done = []
    for i in range(max(len(a), len(b))):
        for fr in (a, b):
            if i < len(fr):
                p = r.feed(*fr[i], 0)
                if p is not None:
                    done.append(p)
    assert sorted(p.src for p in done) == [1, 2]
    assert {p.src: p.payload for p in done} == {1: bytes(range(40)), 2: bytes(range(100, 130))}
    assert rc.total == 0


@pytest.mark.parametrize("version", [1, 2])
def test_lost_middle_frame_is_counted_and_dropped(version: int) -> None:
    rc = RejectCounters()
    r = cfp.Reassembler(version, rc, name="x")
    fr = fragments(version, header(version), bytes(40))
    del fr[2]
    assert all(r.feed(i, d, 0) is None for i, d in fr)
    assert rc.get("x", "fragment") >= 1
    assert r.pending == 0


@pytest.mark.parametrize("version", [1, 2])
def test_more_without_begin(version: int) -> None:
    rc = RejectCounters()
    r = cfp.Reassembler(version, rc, name="x")
    fr = fragments(version, header(version), bytes(40))
    assert r.feed(*fr[1], 0) is None
    assert rc.get("x", "fragment") == 1


@pytest.mark.parametrize("version", [1, 2])
def test_timeout_drops_incomplete_packet(version: int) -> None:
    rc = RejectCounters()
    r = cfp.Reassembler(version, rc, name="x", timeout_ns=1_000_000)
    fr = fragments(version, header(version), bytes(40))
    r.feed(*fr[0], 10)
    r.feed(*fr[1], 500_010)
    assert r.expire(1_500_010) == 0  # exactly at the timeout: still alive
    assert r.pending == 1
    assert r.expire(1_500_011) == 1
    assert rc.get("x", "timeout") == 1 and r.pending == 0
    # the rest of the packet now arrives: counted as fragments without a BEGIN
    for f in fr[2:]:
        assert r.feed(*f, 1_600_000) is None
    assert rc.get("x", "fragment") == len(fr) - 2


def test_v1_short_begin_and_bad_length_field() -> None:
    rc = RejectCounters()
    r = cfp.Reassembler(1, rc, name="x")
    h = header(1)
    assert r.feed(cfp.cfp1_id(3, 9, 0, 0, 1), b"\x00\x01", 0) is None
    assert rc.get("x", "length") == 1
    # length field says 300 bytes (> MTU)
    bad = h.to_bytes() + (300).to_bytes(2, "big")
    assert r.feed(cfp.cfp1_id(3, 9, 0, (300 + 5) // 8, 1), bad, 0) is None
    # length field disagrees with the remain field
    bad = h.to_bytes() + (20).to_bytes(2, "big")
    assert r.feed(cfp.cfp1_id(3, 9, 0, 0, 2), bad, 0) is None
    assert rc.get("x", "length") == 3


def test_v1_overflowing_frame() -> None:
    rc = RejectCounters()
    r = cfp.Reassembler(1, rc, name="x")
    fr = cfp.fragment_v1(header(1), bytes(12), 7)  # 2 + 8 + 2 payload bytes
    r.feed(*fr[0], 0)
    r.feed(*fr[1], 0)
    assert r.feed(fr[2][0], bytes(8), 0) is None  # 8 bytes where 2 remain
    assert rc.get("x", "fragment") == 1


def test_buffer_limit() -> None:
    rc = RejectCounters()
    r = cfp.Reassembler(1, rc, name="x", max_buffers=2)
    for ident in range(3):
        r.feed(*cfp.fragment_v1(header(1), bytes(40), ident)[0], 0)
    assert r.pending == 2 and rc.get("x", "fragment") == 1


def test_new_begin_supersedes_incomplete_packet() -> None:
    rc = RejectCounters()
    r = cfp.Reassembler(2, rc, name="x")
    h = header(2)
    first = cfp.fragment_v2(h, bytes(30), 3, 1)
    second = cfp.fragment_v2(h, b"hello world!", 3, 1)  # same sc: same reassembly key
    r.feed(*first[0], 0)
    out = [r.feed(i, d, 0) for i, d in second]
    assert out[-1] is not None and out[-1].payload == b"hello world!"
    assert rc.get("x", "fragment") == 1


@pytest.mark.parametrize("version", [1, 2])
@given(frames=st.lists(st.tuples(st.integers(0, (1 << 29) - 1), st.binary(max_size=8)),
                       max_size=40))
@settings(max_examples=100, deadline=None)
def test_fuzz_random_frames_never_raise(version: int, frames: list[tuple[int, bytes]]) -> None:
    rc = RejectCounters()
    r = cfp.Reassembler(version, rc)
    for t, (i, d) in enumerate(frames):
        p = r.feed(i, d, t * 1000)
        if p is not None:
            assert len(p.payload) <= cfp.CSP_CAN_MTU
    r.expire(10**12)
    assert r.pending == 0
