"""CSP (CubeSat Space Protocol) over CAN: headers, CFP fragmentation, CRC32-C, nodes."""

from drivers.csp.cfp import Reassembler, fragment_v1, fragment_v2
from drivers.csp.crc32c import crc32c
from drivers.csp.header import (
    FLAG_CRC32,
    PRIO_CRITICAL,
    PRIO_HIGH,
    PRIO_LOW,
    PRIO_NORM,
    CspHeader,
    CspPacket,
)
from drivers.csp.node import CspNode

__all__ = [
    "FLAG_CRC32", "PRIO_CRITICAL", "PRIO_HIGH", "PRIO_LOW", "PRIO_NORM", "CspHeader", "CspNode",
    "CspPacket", "Reassembler", "crc32c", "fragment_v1", "fragment_v2",
]
