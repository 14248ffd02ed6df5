"""Golden vectors for CSP 1.x / 2.x headers and CFP identifiers, worked out by hand.

Every expected value below is written as the concatenated bit fields of the
libcsp specification (csp_types.h / csp_id.c / csp_if_can.c), converted with
``int(bits, 2)``, so the test does not reuse the packing code under test.
"""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.csp import cfp
from drivers.csp.crc32c import crc32c
from drivers.csp.header import CspHeader
from drivers.errors import DecodeError


def bits(*fields: tuple[int, int]) -> int:
    """Concatenate (value, width) fields MSB first into an integer via a bit string."""
    s = "".join(format(v, f"0{w}b") for v, w in fields)
    assert all(len(format(v, "b")) <= w for v, w in fields)
    return int(s, 2)


def test_csp1_header_golden() -> None:
    # prio=2 (normal), src=1, dst=10, dport=7, sport=32, flags=CRC32 (0x01)
    # 10 | 00001 | 01010 | 000111 | 100000 | 00000001
    # = 1000 0010 1010 0001 1110 0000 0000 0001 = 0x82A1E001
    h = CspHeader(prio=2, src=1, dst=10, dport=7, sport=32, flags=0x01, version=1)
    assert h.to_int() == bits((2, 2), (1, 5), (10, 5), (7, 6), (32, 6), (1, 8)) == 0x82A1E001
    assert h.to_bytes() == bytes.fromhex("82A1E001")
    assert CspHeader.from_bytes(bytes.fromhex("82A1E001"), 1) == h


def test_csp2_header_golden() -> None:
    # prio=2, dst=10, src=1, dport=7, sport=32, flags=0x01
    # 10 | 00000000001010 | 00000000000001 | 000111 | 100000 | 000001
    # first 16 bits 1000 0000 0000 1010 = 0x800A; last 32 bits 0x00047801
    h = CspHeader(prio=2, src=1, dst=10, dport=7, sport=32, flags=0x01, version=2)
    assert h.to_int() == bits((2, 2), (10, 14), (1, 14), (7, 6), (32, 6), (1, 6))
    assert h.to_bytes() == bytes.fromhex("800A00047801")
    assert CspHeader.from_bytes(bytes.fromhex("800A00047801"), 2) == h


def test_csp2_header_wide_addresses() -> None:
    # 14-bit addresses: dst=0x2ABC, src=0x1555 (alternating bits), prio=3, ports 63/0, flags 0
    h = CspHeader(prio=3, src=0x1555, dst=0x2ABC, dport=63, sport=0, flags=0, version=2)
    expect = bits((3, 2), (0x2ABC, 14), (0x1555, 14), (63, 6), (0, 6), (0, 6))
    assert h.to_bytes() == expect.to_bytes(6, "big")


@pytest.mark.parametrize(
    "kwargs",
    [
        {"prio": 4, "src": 0, "dst": 0, "dport": 0, "sport": 0},
        {"prio": 0, "src": 32, "dst": 0, "dport": 0, "sport": 0},
        {"prio": 0, "src": 0, "dst": 0, "dport": 64, "sport": 0},
        {"prio": 0, "src": 0, "dst": 0, "dport": 0, "sport": -1},
    ],
)
def test_header_rejects_out_of_range_fields(kwargs: dict[str, int]) -> None:
    with pytest.raises(ValueError, match="outside"):
        CspHeader(version=1, **kwargs)


def test_header_rejects_wrong_length() -> None:
    with pytest.raises(DecodeError) as ei:
        CspHeader.from_bytes(b"\x00\x01\x02", 1)
    assert ei.value.reason == "length"


@given(
    st.integers(0, 3), st.integers(0, 31), st.integers(0, 31), st.integers(0, 63),
    st.integers(0, 63), st.integers(0, 255),
)
def test_csp1_header_roundtrip(p: int, s: int, d: int, dp: int, sp: int, f: int) -> None:
    h = CspHeader(p, s, d, dp, sp, f, 1)
    assert CspHeader.from_bytes(h.to_bytes(), 1) == h


@given(
    st.integers(0, 3), st.integers(0, 0x3FFF), st.integers(0, 0x3FFF), st.integers(0, 63),
    st.integers(0, 63), st.integers(0, 63),
)
def test_csp2_header_roundtrip(p: int, s: int, d: int, dp: int, sp: int, f: int) -> None:
    h = CspHeader(p, s, d, dp, sp, f, 2)
    assert CspHeader.from_bytes(h.to_bytes(), 2) == h


def test_cfp1_frames_golden() -> None:
    # 10-byte payload, src=1 -> dst=10, CFP ident 5, header flags 0.
    # BEGIN: remain = (10 + 6 - 1) // 8 = 1; id bits src|dst|type|remain|ident:
    # 00001 | 01010 | 0 | 00000001 | 0000000101 = 0x01500405
    # MORE: remain = (10 - 2 - 8 + 7) // 8 = 0: 00001 | 01010 | 1 | 00000000 | 0000000101
    h = CspHeader(prio=2, src=1, dst=10, dport=7, sport=32, flags=0, version=1)
    payload = bytes(range(0xA0, 0xAA))
    frames = cfp.fragment_v1(h, payload, ident=5)
    id0 = bits((1, 5), (10, 5), (0, 1), (1, 8), (5, 10))
    id1 = bits((1, 5), (10, 5), (1, 1), (0, 8), (5, 10))
    assert id0 == 0x01500405 and id1 == 0x01540005
    assert frames == [
        (id0, bytes.fromhex("82A1E000") + bytes.fromhex("000A") + payload[:2]),
        (id1, payload[2:]),
    ]


def test_cfp1_remain_counts_down() -> None:
    # 30 bytes: 6 + 30 = 36 bytes -> 5 frames (2 + 8 + 8 + 8 + 4 payload bytes), remain 4..0
    h = CspHeader(2, 3, 4, 10, 11, 0, 1)
    frames = cfp.fragment_v1(h, bytes(30), ident=1023)
    assert [cfp.cfp1_fields(i)[3] for i, _ in frames] == [4, 3, 2, 1, 0]
    assert [cfp.cfp1_fields(i)[2] for i, _ in frames] == [0, 1, 1, 1, 1]
    assert [len(d) for _, d in frames] == [8, 8, 8, 8, 4]
    assert all(cfp.cfp1_fields(i)[4] == 1023 for i, _ in frames)


def test_cfp2_frames_golden() -> None:
    # 10-byte payload, prio 2, src=1 (sender 1) -> dst=10, sc=0.
    # frame 0: prio|dst|sender|sc|fc|begin|end = 10|00000000001010|000001|00|000|1|0
    # frame 1:                                   10|00000000001010|000001|00|001|0|1
    # data 0: src|dport|sport|flags = 00000000000001|000111|100000|000000 = 0x00047800, then 4 bytes
    h = CspHeader(prio=2, src=1, dst=10, dport=7, sport=32, flags=0, version=2)
    payload = bytes(range(0xA0, 0xAA))
    frames = cfp.fragment_v2(h, payload, sender=1, sc=0)
    id0 = bits((2, 2), (10, 14), (1, 6), (0, 2), (0, 3), (1, 1), (0, 1))
    id1 = bits((2, 2), (10, 14), (1, 6), (0, 2), (1, 3), (0, 1), (1, 1))
    assert id0 == 0x10014082 and id1 == 0x10014085
    assert frames == [(id0, bytes.fromhex("00047800") + payload[:4]), (id1, payload[4:])]


def test_cfp2_short_packet_is_one_frame_with_begin_and_end() -> None:
    h = CspHeader(1, 5, 6, 7, 8, 0, 2)
    frames = cfp.fragment_v2(h, b"\x01\x02", sender=5, sc=3)
    assert len(frames) == 1
    prio, dst, sender, sc, fc, begin, end = cfp.cfp2_fields(frames[0][0])
    assert (prio, dst, sender, sc, fc, begin, end) == (1, 6, 5, 3, 0, True, True)


def test_fragment_rejects_oversize() -> None:
    with pytest.raises(ValueError, match="MTU"):
        cfp.fragment_v1(CspHeader(0, 1, 2, 3, 4, 0, 1), bytes(257), 0)


def test_crc32c_check_value() -> None:
    # Published check value of CRC-32C (Castagnoli), e.g. RFC 3720 / the CRC catalogue
    assert crc32c(b"123456789") == 0xE3069283
    assert crc32c(b"") == 0
    # streaming gives the same result as one block
    assert crc32c(b"56789", crc32c(b"1234")) == 0xE3069283


def test_crc32c_rfc3720_vectors() -> None:
    # RFC 3720 appendix B.4: 32 bytes of zeros -> 0x8A9136AA, of 0xFF -> 0x62A8AB43
    assert crc32c(bytes(32)) == 0x8A9136AA
    assert crc32c(b"\xff" * 32) == 0x62A8AB43
