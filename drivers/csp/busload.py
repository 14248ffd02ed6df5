"""Exact on-the-wire length of classic CAN frames (bit stuffing included) and bus load.

A CAN 2.0 data frame is, in order: SOF, arbitration field, control field,
data, CRC-15, then CRC delimiter, ACK slot + delimiter, 7-bit EOF and a 3-bit
intermission. Bit stuffing (a complementary bit after five equal bits) applies
from SOF to the end of the CRC sequence. For a 29-bit identifier the
stuffable part is 54 + 8n bits (n data bytes) and the fixed tail 13 bits, so a
frame takes between 67 + 8n and 67 + 8n + ⌊(54 + 8n − 1)/4⌋ bit times (the
worst case of Davis et al., Real-Time Systems 35, 2007). Used by the bus-load
benchmark (the default harness must stay under 40 % of a 1 Mbit/s bus).
"""

from __future__ import annotations

from collections.abc import Iterable

import can

CRC15_POLY = 0x4599  # x^15 + x^14 + x^10 + x^8 + x^7 + x^4 + x^3 + 1
TAIL_BITS = 1 + 2 + 7 + 3  # CRC delimiter, ACK slot + delimiter, EOF, intermission


def crc15(bits: Iterable[int]) -> int:
    """CAN CRC-15 of a bit sequence (MSB first, register starts at 0)."""
    reg = 0
    for b in bits:
        top = ((reg >> 14) & 1) ^ (b & 1)
        reg = (reg << 1) & 0x7FFF
        if top:
            reg ^= CRC15_POLY
    return reg


def _bits(value: int, width: int) -> list[int]:
    return [(value >> i) & 1 for i in range(width - 1, -1, -1)]


def stuffable_bits(can_id: int, data: bytes, extended: bool = True) -> list[int]:
    """SOF .. CRC sequence of a data frame, before stuffing."""
    n = len(data)
    if n > 8:
        raise ValueError(f"classic CAN carries at most 8 data bytes, got {n}")
    if extended:
        if not 0 <= can_id < 1 << 29:
            raise ValueError(f"extended identifier {can_id:#x} wider than 29 bits")
        head = [0, *_bits(can_id >> 18, 11), 1, 1, *_bits(can_id & 0x3FFFF, 18), 0, 0, 0]
    else:
        if not 0 <= can_id < 1 << 11:
            raise ValueError(f"standard identifier {can_id:#x} wider than 11 bits")
        head = [0, *_bits(can_id, 11), 0, 0, 0]
    body = head + _bits(n, 4) + [b for byte in data for b in _bits(byte, 8)]
    return body + _bits(crc15(body), 15)


def stuff_count(bits: Iterable[int]) -> int:
    """Number of stuff bits a transmitter inserts into ``bits``."""
    count = 0
    run = 0
    last = -1
    for b in bits:
        if b == last:
            run += 1
        else:
            last, run = b, 1
        if run == 5:
            count += 1
            last, run = 1 - b, 1  # the stuff bit starts a new run
    return count


def frame_bits(msg: can.Message) -> int:
    """Bit times a classic CAN data frame occupies on the bus (with stuffing and IFS)."""
    bits = stuffable_bits(int(msg.arbitration_id), bytes(msg.data), bool(msg.is_extended_id))
    return len(bits) + stuff_count(bits) + TAIL_BITS


def worst_case_bits(n_bytes: int, extended: bool = True) -> int:
    """Upper bound of :func:`frame_bits` for ``n_bytes`` of data (Davis et al. 2007)."""
    g = 54 if extended else 34
    return 8 * n_bytes + g + TAIL_BITS + (g + 8 * n_bytes - 1) // 4


def bus_load(frames: Iterable[can.Message], duration_s: float, bitrate: float = 1e6) -> float:
    """Fraction of the bus occupied by ``frames`` over ``duration_s`` at ``bitrate`` [bit/s]."""
    if duration_s <= 0 or bitrate <= 0:
        raise ValueError("bus_load: duration_s and bitrate must be positive")
    return sum(frame_bits(m) for m in frames) / (duration_s * bitrate)
