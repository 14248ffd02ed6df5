"""OEM7 BESTXYZB: golden frame with an independently computed CRC, round trips, resync."""

from __future__ import annotations

import binascii
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.codecs import oem719
from drivers.codecs.common import Receiver
from drivers.errors import DecodeError, RejectCounters
from vleo_hil.messages import GpsSample


def crc_bitwise(data: bytes) -> int:
    """NovAtel CRC-32 bit by bit: reflected poly 0xEDB88320, register starts at 0, no final XOR."""
    reg = 0
    for byte in data:
        reg ^= byte
        for _ in range(8):
            reg = (reg >> 1) ^ (0xEDB88320 * (reg & 1))
    return reg


# NovAtel's published example (APN-030 "32-Bit CRC and XOR Checksum Computation"): the
# CRC of an ASCII log covers the characters between '#' and '*'.
NOVATEL_BESTPOSA = (
    b"BESTPOSA,COM1,0,65.5,FINESTEERING,1254,412250.000,00000000,4ca6,34084;"
    b"SOL_COMPUTED,SINGLE,51.11638281392,-114.03823667672,1057.5312,-16.2713,"
    b'WGS84,1.7067,1.3294,2.6578,"",0.000,0.000,8,8,0,0,0,0,0,0'
)
NOVATEL_BESTPOSA_CRC = 0xF8A1C3E1


SAMPLE = GpsSample(t_ns=123, r_ECEF_m=(4_000_000.5, -3_000_000.25, 4_500_000.125),
                   v_ECEF_mps=(-1000.5, 7000.25, 1.0), gps_week=2345, gps_ms=345_600_000,
                   valid=True, sigma_r_m=1.5)


def test_crc_implementations_agree() -> None:
    for data in (b"", b"123456789", bytes(range(256)), b"\xaa\x44\x12\x1c"):
        assert oem719.novatel_crc32(data) == crc_bitwise(data)
    # the standard CRC-32 of "123456789" is 0xCBF43926; without init/final XOR it differs
    assert binascii.crc32(b"123456789") == 0xCBF43926
    assert oem719.novatel_crc32(b"123456789") != 0xCBF43926


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=300))
def test_crc_equals_bitwise_on_any_bytes(data: bytes) -> None:
    assert oem719.novatel_crc32(data) == crc_bitwise(data)


def test_crc_matches_novatel_published_example() -> None:
    assert crc_bitwise(NOVATEL_BESTPOSA) == NOVATEL_BESTPOSA_CRC
    assert oem719.novatel_crc32(NOVATEL_BESTPOSA) == NOVATEL_BESTPOSA_CRC


def test_golden_frame() -> None:
    # header fields at the offsets of the OEM7 manual, little-endian
    header = (
        b"\xaa\x44\x12"             # 0  sync
        + bytes([28])               # 3  header length
        + (241).to_bytes(2, "little")   # 4  message ID BESTXYZ
        + bytes([0x00])             # 6  message type: binary, original
        + bytes([0x20])             # 7  port COM1
        + (112).to_bytes(2, "little")   # 8  message length
        + (0).to_bytes(2, "little")     # 10 sequence
        + bytes([0])                # 12 idle time
        + bytes([180])              # 13 time status FINESTEERING
        + (2345).to_bytes(2, "little")  # 14 week
        + (345_600_000).to_bytes(4, "little")  # 16 ms
        + (0).to_bytes(4, "little")     # 20 receiver status
        + (0).to_bytes(2, "little")     # 24 reserved
        + (16248).to_bytes(2, "little")  # 26 software build
    )
    assert len(header) == 28
    body = b"".join([
        (0).to_bytes(4, "little"), (16).to_bytes(4, "little"),   # SOL_COMPUTED, SINGLE
        struct.pack("<d", 4_000_000.5), struct.pack("<d", -3_000_000.25),
        struct.pack("<d", 4_500_000.125),
        struct.pack("<f", 1.5) * 3,
        (0).to_bytes(4, "little"), (8).to_bytes(4, "little"),    # SOL_COMPUTED, DOPPLER
        struct.pack("<d", -1000.5), struct.pack("<d", 7000.25), struct.pack("<d", 1.0),
        struct.pack("<f", 0.03) * 3,
        b"0\x00\x00\x00",                                        # station id
        struct.pack("<f", 0.0) * 3,                              # latency, diff age, sol age
        bytes([12, 12, 12, 12, 0, 0, 0, 0]),
    ])
    assert len(body) == 112
    expect = header + body
    expect += crc_bitwise(expect).to_bytes(4, "little")
    got = oem719.encode_bestxyz(SAMPLE)
    assert got == expect
    assert len(got) == oem719.FRAME_LEN == 144
    msg, gps_time = oem719.decode_bestxyz(got, t_ns=123)
    assert msg == SAMPLE
    assert gps_time == 2345 * 604_800_000 + 345_600_000


@given(
    r=st.tuples(*[st.floats(-5e7, 5e7, allow_nan=False)] * 3),
    v=st.tuples(*[st.floats(-2e4, 2e4, allow_nan=False)] * 3),
    week=st.integers(0, 0xFFFF), ms=st.integers(0, 604_799_999), valid=st.booleans(),
    sigma=st.floats(0, 1e6),
)
@settings(max_examples=80, deadline=None)
def test_roundtrip(r: tuple[float, float, float], v: tuple[float, float, float], week: int,
                   ms: int, valid: bool, sigma: float) -> None:
    m = GpsSample(t_ns=5, r_ECEF_m=r, v_ECEF_mps=v, gps_week=week, gps_ms=ms, valid=valid,
                  sigma_r_m=sigma)
    back, _ = oem719.decode_bestxyz(oem719.encode_bestxyz(m), t_ns=5)
    assert back.r_ECEF_m == r and back.v_ECEF_mps == v  # float64 on the wire: exact
    assert (back.gps_week, back.gps_ms, back.valid) == (week, ms, valid)
    assert back.sigma_r_m == pytest.approx(sigma, rel=1e-7, abs=1e-30)  # float32 on the wire


def reseal(frame: bytearray) -> bytes:
    frame[-4:] = oem719.novatel_crc32(bytes(frame[:-4])).to_bytes(4, "little")
    return bytes(frame)


@pytest.mark.parametrize(
    ("offset", "value", "reason"),
    [
        (0, b"\xab", "sync"),
        (3, b"\x1d", "sync"),
        (4, (42).to_bytes(2, "little"), "command"),          # other log
        (6, b"\x20", "command"),                             # ASCII format bits
        (13, b"\x07", "range"),                              # unknown time status
        (16, (604_800_000).to_bytes(4, "little"), "range"),  # ms beyond the week
        (28, (99).to_bytes(4, "little"), "range"),           # unknown solution status
        (28 + 8, struct.pack("<d", float("nan")), "nonfinite"),
        (28 + 8, struct.pack("<d", 1e9), "range"),           # position beyond ±5e7 m
        (28 + 52, struct.pack("<d", float("inf")), "nonfinite"),
        (28 + 32, struct.pack("<f", -1.0), "range"),         # negative sigma
    ],
)
def test_bad_fields(offset: int, value: bytes, reason: str) -> None:
    frame = bytearray(oem719.encode_bestxyz(SAMPLE))
    frame[offset : offset + len(value)] = value
    with pytest.raises(DecodeError) as ei:
        oem719.decode_bestxyz(reseal(frame), t_ns=0)
    assert ei.value.reason == reason


def test_bad_crc_and_length() -> None:
    frame = bytearray(oem719.encode_bestxyz(SAMPLE))
    frame[50] ^= 1
    with pytest.raises(DecodeError) as ei:
        oem719.decode_bestxyz(bytes(frame), t_ns=0)
    assert ei.value.reason == "crc"
    with pytest.raises(DecodeError) as ei:
        oem719.decode_bestxyz(oem719.encode_bestxyz(SAMPLE)[:-1], t_ns=0)
    assert ei.value.reason == "length"


def test_stale_and_repeated_gps_time() -> None:
    counters = RejectCounters()
    rx = Receiver("gps", oem719.decode_bestxyz, counters, seq_bits=48)
    times = [(2345, 1000, True), (2345, 1000, False), (2345, 999, False), (2346, 0, True)]
    for week, ms, ok in times:
        m = GpsSample(t_ns=0, r_ECEF_m=(1.0, 2.0, 3.0), v_ECEF_mps=(0.0, 0.0, 0.0),
                      gps_week=week, gps_ms=ms, valid=True, sigma_r_m=1.0)
        assert (rx(oem719.encode_bestxyz(m), t_ns=0) is not None) == ok
    assert counters.by_reason("gps") == {"repeated_seq": 1, "stale_seq": 1}


@given(garbage=st.lists(st.binary(max_size=40), min_size=3, max_size=3),
       chunk=st.integers(1, 50))
@settings(max_examples=80, deadline=None)
def test_deframer_resynchronises(garbage: list[bytes], chunk: int) -> None:
    f1 = oem719.encode_bestxyz(SAMPLE)
    f2 = oem719.encode_bestxyz(GpsSample(t_ns=0, r_ECEF_m=(1.0, 2.0, 3.0),
                                         v_ECEF_mps=(4.0, 5.0, 6.0), gps_week=1, gps_ms=2,
                                         valid=False, sigma_r_m=9.0))
    truncated = f1[:70]  # a frame cut off mid-way, then the stream goes on
    stream = garbage[0] + f1 + garbage[1] + truncated + b"\xaa\x44\x12" + garbage[2] + f2
    d = oem719.Oem7Deframer()
    out: list[bytes] = []
    for i in range(0, len(stream), chunk):
        out.extend(d.feed(stream[i : i + chunk]))
    assert out[0] == f1 and out[-1] == f2
    assert all(x in (f1, f2) for x in out)


@given(junk=st.binary(max_size=300))
@settings(max_examples=150, deadline=None)
def test_fuzz_decoder_and_deframer(junk: bytes) -> None:
    try:
        oem719.decode_bestxyz(junk, t_ns=0)
    except DecodeError:
        pass
    else:  # pragma: no cover - a random CRC match is a 2**-32 event
        raise AssertionError("random bytes decoded")
    for fr in oem719.Oem7Deframer().feed(junk):
        assert oem719.novatel_crc32(fr[:-4]) == int.from_bytes(fr[-4:], "little")
