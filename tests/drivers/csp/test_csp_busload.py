"""CAN frame length with bit stuffing, against published check values and bounds."""

from __future__ import annotations

import can
from hypothesis import given
from hypothesis import strategies as st

from drivers.csp.busload import (
    TAIL_BITS,
    bus_load,
    crc15,
    frame_bits,
    stuff_count,
    stuffable_bits,
    worst_case_bits,
)


def test_crc15_check_value() -> None:
    # CRC-15/CAN of "123456789" is 0x059E (CRC catalogue, width 15, poly 0x4599, init 0)
    bits = [(b >> i) & 1 for b in b"123456789" for i in range(7, -1, -1)]
    assert crc15(bits) == 0x059E


def test_stuffing_by_hand() -> None:
    assert stuff_count([0] * 4) == 0
    assert stuff_count([0] * 5) == 1            # 00000 [1]
    # stuff bits count in the next run: 00000 [1] 1111 is five ones -> [0]
    assert stuff_count([0] * 5 + [1] * 4) == 2
    assert stuff_count([0] * 5 + [1] * 3) == 1   # 00000 [1] 111: only four ones
    assert stuff_count([0, 1] * 20) == 0
    assert stuff_count([1] * 10) == 2            # 11111 [0] 11111 [0]
    assert stuff_count([1] * 9) == 1             # 11111 [0] 1111


def test_extended_frame_length_bounds() -> None:
    for n in range(9):
        lo = 54 + 8 * n + TAIL_BITS
        assert worst_case_bits(n) == lo + (54 + 8 * n - 1) // 4
    assert worst_case_bits(8) == 160  # the textbook figure for 8-byte extended frames
    assert worst_case_bits(8, extended=False) == 135  # and for 11-bit frames


@given(cid=st.integers(0, (1 << 29) - 1), data=st.binary(max_size=8))
def test_frame_bits_within_bounds(cid: int, data: bytes) -> None:
    m = can.Message(arbitration_id=cid, data=data, is_extended_id=True)
    bits = stuffable_bits(cid, data)
    assert len(bits) == 54 + 8 * len(data)
    assert 67 + 8 * len(data) <= frame_bits(m) <= worst_case_bits(len(data))


def test_bus_load() -> None:
    m = can.Message(arbitration_id=0x1234567, data=bytes(8), is_extended_id=True)
    b = frame_bits(m)
    assert bus_load([m] * 1000, 1.0) == b * 1000 / 1e6
