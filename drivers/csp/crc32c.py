"""CRC32-C (Castagnoli) as used by libcsp's CRC32 option.

Reflected polynomial 0x82F63B78 (normal form 0x1EDC6F41), initial value
0xFFFFFFFF, final XOR 0xFFFFFFFF. Check value for ``b"123456789"`` is
0xE3069283. libcsp appends it in network byte order (big-endian) after the
data and sets the CRC32 header flag; by default the CRC covers the data only
(libcsp 2.x, and 1.x with ``include_header = false``).
"""

from __future__ import annotations

POLY_REFLECTED = 0x82F63B78


def _make_table() -> tuple[int, ...]:
    table = []
    for i in range(256):
        c = i
        for _ in range(8):
            c = (c >> 1) ^ POLY_REFLECTED if c & 1 else c >> 1
        table.append(c)
    return tuple(table)


_TABLE = _make_table()


def crc32c(data: bytes, crc: int = 0) -> int:
    """CRC32-C of ``data``; pass a previous result as ``crc`` to continue a stream."""
    c = crc ^ 0xFFFFFFFF
    table = _TABLE
    for b in data:
        c = table[(c ^ b) & 0xFF] ^ (c >> 8)
    return c ^ 0xFFFFFFFF
