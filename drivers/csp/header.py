"""CSP packet headers, version 1 (32 bit) and version 2 (48 bit).

Both are sent in network byte order (big-endian). Field layout (MSB first),
from libcsp ``csp_types.h`` / ``csp_id.c``:

CSP 1.x (4 bytes)::

    prio:2 | src:5 | dst:5 | dport:6 | sport:6 | flags:8

CSP 2.x (6 bytes)::

    prio:2 | dst:14 | src:14 | dport:6 | sport:6 | flags:6

Flags (both versions): 0x01 CRC32, 0x02 RDP, 0x04 XTEA, 0x08 HMAC
(1.x also has 0x10 FRAG). Priorities: 0 critical, 1 high, 2 normal, 3 low.
See docs/protocols.md for the derivation of the golden vectors.
"""

from __future__ import annotations

from dataclasses import dataclass

from drivers.errors import DecodeError

PRIO_CRITICAL = 0
PRIO_HIGH = 1
PRIO_NORM = 2
PRIO_LOW = 3

FLAG_CRC32 = 0x01
FLAG_RDP = 0x02
FLAG_XTEA = 0x04
FLAG_HMAC = 0x08
FLAG_FRAG = 0x10  # 1.x only

#: Largest node address per CSP version (5 bits in 1.x, 14 bits in 2.x).
MAX_ADDRESS = {1: 31, 2: 0x3FFF}
#: Broadcast address per CSP version.
BROADCAST = {1: 31, 2: 0x3FFF}
MAX_PORT = 63
MAX_FLAGS = {1: 0xFF, 2: 0x3F}
HEADER_SIZE = {1: 4, 2: 6}


@dataclass(frozen=True, slots=True)
class CspHeader:
    """One CSP header; ``version`` selects the 1.x or 2.x bit layout."""

    prio: int
    src: int
    dst: int
    dport: int
    sport: int
    flags: int = 0
    version: int = 1

    def __post_init__(self) -> None:
        if self.version not in (1, 2):
            raise ValueError(f"CspHeader: version must be 1 or 2, got {self.version!r}")
        amax = MAX_ADDRESS[self.version]
        for name, value, hi in (
            ("prio", self.prio, 3),
            ("src", self.src, amax),
            ("dst", self.dst, amax),
            ("dport", self.dport, MAX_PORT),
            ("sport", self.sport, MAX_PORT),
            ("flags", self.flags, MAX_FLAGS[self.version]),
        ):
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= hi:
                raise ValueError(
                    f"CspHeader: {name}={value!r} outside 0..{hi} for CSP {self.version}.x"
                )

    def to_int(self) -> int:
        """Header as an unsigned integer (32 bit for 1.x, 48 bit for 2.x)."""
        if self.version == 1:
            return (
                (self.prio << 30) | (self.src << 25) | (self.dst << 20)
                | (self.dport << 14) | (self.sport << 8) | self.flags
            )
        return (
            (self.prio << 46) | (self.dst << 32) | (self.src << 18)
            | (self.dport << 12) | (self.sport << 6) | self.flags
        )

    def to_bytes(self) -> bytes:
        """Header in network byte order (4 or 6 bytes)."""
        return self.to_int().to_bytes(HEADER_SIZE[self.version], "big")

    @classmethod
    def from_int(cls, value: int, version: int = 1) -> CspHeader:
        """Inverse of :meth:`to_int`."""
        if version == 1:
            if not 0 <= value < 1 << 32:
                raise DecodeError("length", f"CSP 1.x header {value:#x} wider than 32 bits")
            return cls(
                prio=(value >> 30) & 0x3, src=(value >> 25) & 0x1F, dst=(value >> 20) & 0x1F,
                dport=(value >> 14) & 0x3F, sport=(value >> 8) & 0x3F, flags=value & 0xFF,
                version=1,
            )
        if version == 2:
            if not 0 <= value < 1 << 48:
                raise DecodeError("length", f"CSP 2.x header {value:#x} wider than 48 bits")
            return cls(
                prio=(value >> 46) & 0x3, dst=(value >> 32) & 0x3FFF, src=(value >> 18) & 0x3FFF,
                dport=(value >> 12) & 0x3F, sport=(value >> 6) & 0x3F, flags=value & 0x3F,
                version=2,
            )
        raise ValueError(f"CspHeader: version must be 1 or 2, got {version!r}")

    @classmethod
    def from_bytes(cls, data: bytes, version: int = 1) -> CspHeader:
        """Parse a header from exactly 4 (1.x) or 6 (2.x) bytes."""
        n = HEADER_SIZE.get(version)
        if n is None:
            raise ValueError(f"CspHeader: version must be 1 or 2, got {version!r}")
        if len(data) != n:
            raise DecodeError("length", f"CSP {version}.x header needs {n} bytes, got {len(data)}")
        return cls.from_int(int.from_bytes(data, "big"), version)


@dataclass(frozen=True, slots=True)
class CspPacket:
    """A reassembled CSP packet: header fields and the payload (CRC stripped)."""

    header: CspHeader
    payload: bytes

    @property
    def src(self) -> int:
        return self.header.src

    @property
    def dst(self) -> int:
        return self.header.dst

    @property
    def dport(self) -> int:
        return self.header.dport

    @property
    def sport(self) -> int:
        return self.header.sport

    @property
    def prio(self) -> int:
        return self.header.prio
