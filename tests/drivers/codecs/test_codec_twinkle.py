"""Twinkle star tracker frames and SLIP framing (RFC 1055)."""

from __future__ import annotations

import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.codecs import twinkle
from drivers.codecs.slip import SlipDeframer, slip_encode
from drivers.errors import DecodeError, RejectCounters
from vleo_hil.messages import StarTrackerSample

SOL = StarTrackerSample(t_ns=42, tracker_id=1, q_ECI2S=(0.5, 0.5, -0.5, 0.5), valid=True,
                        star_count=17)


def test_crc32_check_value() -> None:
    assert twinkle.crc32(b"123456789") == 0xCBF43926  # CRC-32/ISO-HDLC check value


def test_solution_golden_bytes() -> None:
    # addr 1, type 0x02, tm id 0x18, seq 0x0102 LE, t_ns 42 LE u64, four float32 LE
    # (0.5 = 0x3f000000, -0.5 = 0xbf000000), valid 1, stars 17, CRC-32 LE
    body = (bytes([1, 0x02, 0x18]) + bytes.fromhex("0201") + (42).to_bytes(8, "little")
            + bytes.fromhex("0000003f" "0000003f" "000000bf" "0000003f") + bytes([1, 17]))
    import zlib
    expect = body + zlib.crc32(body).to_bytes(4, "little")
    assert twinkle.encode_solution(SOL, 0x0102) == expect
    assert twinkle.decode_solution(expect) == (SOL, 0x0102)


def test_request_roundtrip_and_address_check() -> None:
    req = twinkle.encode_request(1, 77)
    assert twinkle.decode_request(req, tracker_id=1) == (1, 77)
    with pytest.raises(DecodeError) as ei:
        twinkle.decode_request(req, tracker_id=0)
    assert ei.value.reason == "address"
    with pytest.raises(DecodeError) as ei:
        twinkle.decode_solution(req)  # a request where a reply is expected
    assert ei.value.reason == "length"


def reseal(b: bytearray) -> bytes:
    b[-4:] = twinkle.crc32(bytes(b[:-4])).to_bytes(4, "little")
    return bytes(b)


@pytest.mark.parametrize(
    ("offset", "value", "reason"),
    [
        (1, b"\x01", "command"),                      # request type in a reply
        (2, b"\x19", "command"),                      # unknown telemetry id
        (13, struct.pack("<f", float("nan")), "nonfinite"),
        (17, struct.pack("<f", float("-inf")), "nonfinite"),
        (13, struct.pack("<f", 1.5), "range"),        # |q0| > 1
        (13, struct.pack("<f", 0.9), "range"),        # valid but not a unit quaternion
        (29, b"\x02", "range"),                       # valid byte neither 0 nor 1
    ],
)
def test_bad_fields(offset: int, value: bytes, reason: str) -> None:
    b = bytearray(twinkle.encode_solution(SOL, 1))
    b[offset : offset + len(value)] = value
    with pytest.raises(DecodeError) as ei:
        twinkle.decode_solution(reseal(b))
    assert ei.value.reason == reason


def test_bad_crc() -> None:
    b = bytearray(twinkle.encode_solution(SOL, 1))
    b[5] ^= 0x10
    with pytest.raises(DecodeError) as ei:
        twinkle.decode_solution(bytes(b))
    assert ei.value.reason == "crc"


def test_slip_rfc1055_escapes() -> None:
    # END (C0) -> DB DC, ESC (DB) -> DB DD, framed by END on both sides
    assert slip_encode(b"\x01\xc0\x02\xdb\x03") == bytes.fromhex("c0 01 dbdc 02 dbdd 03 c0")
    assert slip_encode(b"") == b"\xc0\xc0"


@given(frames=st.lists(st.binary(min_size=1, max_size=60), max_size=8),
       chunk=st.integers(1, 17))
@settings(max_examples=100, deadline=None)
def test_slip_roundtrip_any_chunking(frames: list[bytes], chunk: int) -> None:
    stream = b"".join(slip_encode(f) for f in frames)
    d = SlipDeframer()
    out: list[bytes] = []
    for i in range(0, len(stream), chunk):
        out.extend(d.feed(stream[i : i + chunk]))
    assert out == frames
    assert d.counters.total == 0


def test_slip_resynchronises_after_garbage() -> None:
    rc = RejectCounters()
    d = SlipDeframer(max_len=40, counters=rc, name="st")
    good = twinkle.encode_solution(SOL, 3)
    stream = (b"garbage before sync" + slip_encode(good)
              + b"\xdb\x01 bad escape" + slip_encode(good)
              + b"\xc0" + bytes(50) + slip_encode(good))   # over-long frame
    out = d.feed(stream)
    assert out == [good, good, good]
    assert rc.get("st", "framing") == 1 and rc.get("st", "length") == 1


@given(junk=st.binary(max_size=200), chunk=st.integers(1, 30))
@settings(max_examples=150, deadline=None)
def test_fuzz_stream_and_decoder(junk: bytes, chunk: int) -> None:
    d = SlipDeframer()
    good = twinkle.encode_solution(SOL, 9)
    stream = junk + slip_encode(good)
    out: list[bytes] = []
    for i in range(0, len(stream), chunk):
        out.extend(d.feed(stream[i : i + chunk]))
    assert out and out[-1] == good  # the good frame after the junk always comes through
    for fr in out[:-1]:
        with pytest.raises(DecodeError):
            twinkle.decode_solution(fr)
