"""CSP-over-CAN fragmentation: CFP of libcsp 1.x and the CSP 2.x CAN format.

Pure functions and a reassembler, with no bus and no clock: time comes in as
``now_ns`` (simulation nanoseconds). All CAN identifiers are 29-bit extended.

CFP 1.x (libcsp ``csp_if_can.c``), identifier MSB first::

    src:5 | dst:5 | type:1 | remain:8 | ident:10        (bits 28..0)

``type`` is BEGIN (0) on the first frame and MORE (1) on the others;
``remain`` counts the frames still to come; ``ident`` is a 10-bit counter per
sender that separates packets. The first frame carries the 4-byte CSP 1.x
header and the 2-byte payload length (both big-endian) and up to 2 payload
bytes; the next frames carry 8 payload bytes each (the last one fewer).
Frames of one packet are matched on (src, dst, ident).

CSP 2.x (libcsp 2.x ``csp_if_can.c``, "CFP2"), identifier MSB first::

    prio:2 | dst:14 | sender:6 | sc:2 | fc:3 | begin:1 | end:1   (bits 28..0)

``sender`` is the low 6 bits of the sending node's address, ``sc`` a 2-bit
packet counter of the sender, ``fc`` a 3-bit fragment counter (0 on the first
frame, then 1, 2, ... modulo 8). The first frame's data starts with the
remaining 32 bits of the 2.x header (src:14 | dport:6 | sport:6 | flags:6,
big-endian) followed by up to 4 payload bytes; the next frames carry up to 8.
There is no length field: ``end`` marks the last frame. Frames of one packet
are matched on (prio, dst, sender, sc).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from drivers.csp.header import CspHeader, CspPacket
from drivers.errors import RejectCounters

CAN_FRAME_SIZE = 8
CAN_EXT_ID_MAX = (1 << 29) - 1
#: libcsp's CSP_CAN_MTU: largest payload (including an appended CRC32) over CAN.
CSP_CAN_MTU = 256
#: libcsp 2.x PBUF timeout: an incomplete packet is dropped 1 s after its last frame.
DEFAULT_TIMEOUT_NS = 1_000_000_000
#: Concurrent packets being reassembled (libcsp: CSP_CAN_PBUF / connection count).
DEFAULT_MAX_BUFFERS = 16

# --- CFP 1.x field sizes and offsets
CFP_HOST_SIZE = 5
CFP_TYPE_SIZE = 1
CFP_REMAIN_SIZE = 8
CFP_ID_SIZE = 10
CFP_ID_OFFSET = 0
CFP_REMAIN_OFFSET = CFP_ID_SIZE  # 10
CFP_TYPE_OFFSET = CFP_REMAIN_OFFSET + CFP_REMAIN_SIZE  # 18
CFP_DST_OFFSET = CFP_TYPE_OFFSET + CFP_TYPE_SIZE  # 19
CFP_SRC_OFFSET = CFP_DST_OFFSET + CFP_HOST_SIZE  # 24
CFP_BEGIN = 0
CFP_MORE = 1
CFP_ID_CONN_MASK = (0x1F << CFP_SRC_OFFSET) | (0x1F << CFP_DST_OFFSET) | 0x3FF
CFP1_OVERHEAD = 6  # 4-byte header + 2-byte length in the first frame

# --- CFP 2.x offsets and masks
CFP2_PRIO_OFFSET = 27
CFP2_DST_OFFSET = 13
CFP2_SENDER_OFFSET = 7
CFP2_SC_OFFSET = 5
CFP2_FC_OFFSET = 2
CFP2_BEGIN_OFFSET = 1
CFP2_END_OFFSET = 0
CFP2_PRIO_MASK = 0x3
CFP2_DST_MASK = 0x3FFF
CFP2_SENDER_MASK = 0x3F
CFP2_SC_MASK = 0x3
CFP2_FC_MASK = 0x7
CFP2_ID_CONN_MASK = (
    (CFP2_PRIO_MASK << CFP2_PRIO_OFFSET) | (CFP2_DST_MASK << CFP2_DST_OFFSET)
    | (CFP2_SENDER_MASK << CFP2_SENDER_OFFSET) | (CFP2_SC_MASK << CFP2_SC_OFFSET)
)


def cfp1_id(src: int, dst: int, ftype: int, remain: int, ident: int) -> int:
    """CFP 1.x CAN identifier from its fields (each masked to its width)."""
    return (
        ((src & 0x1F) << CFP_SRC_OFFSET) | ((dst & 0x1F) << CFP_DST_OFFSET)
        | ((ftype & 0x1) << CFP_TYPE_OFFSET) | ((remain & 0xFF) << CFP_REMAIN_OFFSET)
        | (ident & 0x3FF)
    )


def cfp1_fields(can_id: int) -> tuple[int, int, int, int, int]:
    """``(src, dst, type, remain, ident)`` of a CFP 1.x identifier."""
    return (
        (can_id >> CFP_SRC_OFFSET) & 0x1F, (can_id >> CFP_DST_OFFSET) & 0x1F,
        (can_id >> CFP_TYPE_OFFSET) & 0x1, (can_id >> CFP_REMAIN_OFFSET) & 0xFF,
        can_id & 0x3FF,
    )


def cfp2_id(prio: int, dst: int, sender: int, sc: int, fc: int, begin: bool, end: bool) -> int:
    """CSP 2.x CAN identifier from its fields (each masked to its width)."""
    return (
        ((prio & CFP2_PRIO_MASK) << CFP2_PRIO_OFFSET) | ((dst & CFP2_DST_MASK) << CFP2_DST_OFFSET)
        | ((sender & CFP2_SENDER_MASK) << CFP2_SENDER_OFFSET)
        | ((sc & CFP2_SC_MASK) << CFP2_SC_OFFSET) | ((fc & CFP2_FC_MASK) << CFP2_FC_OFFSET)
        | (int(begin) << CFP2_BEGIN_OFFSET) | (int(end) << CFP2_END_OFFSET)
    )


def cfp2_fields(can_id: int) -> tuple[int, int, int, int, int, bool, bool]:
    """``(prio, dst, sender, sc, fc, begin, end)`` of a CSP 2.x CAN identifier."""
    return (
        (can_id >> CFP2_PRIO_OFFSET) & CFP2_PRIO_MASK,
        (can_id >> CFP2_DST_OFFSET) & CFP2_DST_MASK,
        (can_id >> CFP2_SENDER_OFFSET) & CFP2_SENDER_MASK,
        (can_id >> CFP2_SC_OFFSET) & CFP2_SC_MASK,
        (can_id >> CFP2_FC_OFFSET) & CFP2_FC_MASK, bool((can_id >> CFP2_BEGIN_OFFSET) & 1),
        bool(can_id & 1),
    )


def fragment_v1(
    header: CspHeader, data: bytes, ident: int, mac_dst: int | None = None
) -> list[tuple[int, bytes]]:
    """Split one CSP 1.x packet into CFP frames ``[(can_id, frame_data), ...]``.

    ``ident`` is the sender's 10-bit CFP counter; ``mac_dst`` the next hop's
    address if routed (default: the packet's destination).
    """
    if header.version != 1:
        raise ValueError("fragment_v1: header is not a CSP 1.x header")
    n = len(data)
    if n > CSP_CAN_MTU:
        raise ValueError(f"fragment_v1: payload of {n} bytes exceeds the CAN MTU {CSP_CAN_MTU}")
    dst = header.dst if mac_dst is None else mac_dst
    first = header.to_bytes() + n.to_bytes(2, "big") + data[: CAN_FRAME_SIZE - CFP1_OVERHEAD]
    frames = [(cfp1_id(header.src, dst, CFP_BEGIN, (n + CFP1_OVERHEAD - 1) // 8, ident), first)]
    sent = len(first) - CFP1_OVERHEAD
    while sent < n:
        chunk = data[sent : sent + CAN_FRAME_SIZE]
        sent += len(chunk)
        remain = (n - sent + CAN_FRAME_SIZE - 1) // CAN_FRAME_SIZE
        frames.append((cfp1_id(header.src, dst, CFP_MORE, remain, ident), chunk))
    return frames


def fragment_v2(header: CspHeader, data: bytes, sender: int, sc: int) -> list[tuple[int, bytes]]:
    """Split one CSP 2.x packet into CAN frames ``[(can_id, frame_data), ...]``.

    ``sender`` is the sending interface's address (low 6 bits used), ``sc``
    the sender's packet counter (low 2 bits used).
    """
    if header.version != 2:
        raise ValueError("fragment_v2: header is not a CSP 2.x header")
    n = len(data)
    if n > CSP_CAN_MTU:
        raise ValueError(f"fragment_v2: payload of {n} bytes exceeds the CAN MTU {CSP_CAN_MTU}")
    ext = header.to_int() & 0xFFFFFFFF  # src | dport | sport | flags
    first = ext.to_bytes(4, "big") + data[:4]
    sent = len(first) - 4
    frames = [(cfp2_id(header.prio, header.dst, sender, sc, 0, True, sent == n), first)]
    fc = 1
    while sent < n:
        chunk = data[sent : sent + CAN_FRAME_SIZE]
        sent += len(chunk)
        frames.append((cfp2_id(header.prio, header.dst, sender, sc, fc, False, sent == n), chunk))
        fc += 1
    return frames


@dataclass(slots=True)
class _Buffer:
    header: CspHeader | None
    expected_len: int  # 1.x: from the length field; 2.x: -1 (unknown until END)
    remain: int  # 1.x: frames still expected + 1; 2.x: next fragment counter
    data: bytearray = field(default_factory=bytearray)
    last_ns: int = 0


class Reassembler:
    """Reassembles CAN frames into CSP packets for one CSP version.

    :meth:`feed` returns a completed :class:`CspPacket` or ``None``; bad or
    out-of-order frames are counted in ``counters`` under ``name`` (reasons
    ``length``, ``fragment``, ``timeout``) and never raise.
    """

    def __init__(
        self,
        version: int,
        counters: RejectCounters,
        name: str = "cfp",
        timeout_ns: int = DEFAULT_TIMEOUT_NS,
        max_buffers: int = DEFAULT_MAX_BUFFERS,
        mtu: int = CSP_CAN_MTU,
    ) -> None:
        if version not in (1, 2):
            raise ValueError(f"Reassembler: version must be 1 or 2, got {version!r}")
        if timeout_ns <= 0 or max_buffers <= 0 or mtu <= 0:
            raise ValueError("Reassembler: timeout_ns, max_buffers and mtu must be positive")
        self.version = version
        self.counters = counters
        self.name = name
        self.timeout_ns = timeout_ns
        self.max_buffers = max_buffers
        self.mtu = mtu
        self._bufs: dict[int, _Buffer] = {}

    @property
    def pending(self) -> int:
        """Packets currently half-reassembled."""
        return len(self._bufs)

    def _reject(self, reason: str, key: int | None = None) -> None:
        self.counters.count(self.name, reason)
        if key is not None:
            self._bufs.pop(key, None)

    def expire(self, now_ns: int) -> int:
        """Drop packets whose last frame is older than the timeout; return how many."""
        old = [k for k, b in self._bufs.items() if now_ns - b.last_ns > self.timeout_ns]
        for k in old:
            del self._bufs[k]
        if old:
            self.counters.count(self.name, "timeout", len(old))
        return len(old)

    def feed(self, can_id: int, data: bytes, now_ns: int) -> CspPacket | None:
        """Process one extended-ID CAN frame received at ``now_ns``."""
        if not 0 <= can_id <= CAN_EXT_ID_MAX or len(data) > CAN_FRAME_SIZE:
            self._reject("length")
            return None
        if self.version == 1:
            return self._feed_v1(can_id, bytes(data), now_ns)
        return self._feed_v2(can_id, bytes(data), now_ns)

    def _new_buffer(self, key: int) -> bool:
        if key in self._bufs:
            self._reject("fragment")  # incomplete packet superseded by a new BEGIN
            return True
        if len(self._bufs) >= self.max_buffers:
            self._reject("fragment")  # no free reassembly buffer
            return False
        return True

    def _feed_v1(self, can_id: int, data: bytes, now_ns: int) -> CspPacket | None:
        key = can_id & CFP_ID_CONN_MASK
        _, _, ftype, remain, _ = cfp1_fields(can_id)
        if ftype == CFP_BEGIN:
            if len(data) < CFP1_OVERHEAD:
                self._reject("length", key)
                return None
            if not self._new_buffer(key):
                return None
            header = CspHeader.from_int(int.from_bytes(data[:4], "big"), 1)
            length = int.from_bytes(data[4:6], "big")
            if length > self.mtu or remain != (length + CFP1_OVERHEAD - 1) // CAN_FRAME_SIZE:
                self._reject("length", key)
                return None
            buf = _Buffer(header, length, remain + 1)
            self._bufs[key] = buf
            payload = data[CFP1_OVERHEAD:]
        else:
            got = self._bufs.get(key)
            if got is None:
                self._reject("fragment")  # MORE without BEGIN
                return None
            buf = got
            payload = data
        if remain != buf.remain - 1:
            self._reject("fragment", key)  # a frame was lost
            return None
        buf.remain -= 1
        if len(buf.data) + len(payload) > buf.expected_len:
            self._reject("fragment", key)  # overflow
            return None
        buf.data += payload
        buf.last_ns = now_ns
        if len(buf.data) != buf.expected_len:
            if buf.remain == 0:
                self._reject("fragment", key)  # short frames: ran out of frames
            return None
        del self._bufs[key]
        assert buf.header is not None
        return CspPacket(buf.header, bytes(buf.data))

    def _feed_v2(self, can_id: int, data: bytes, now_ns: int) -> CspPacket | None:
        key = can_id & CFP2_ID_CONN_MASK
        prio, dst, _, _, fc, begin, end = cfp2_fields(can_id)
        if begin:
            if len(data) < 4 or fc != 0:
                self._reject("length" if len(data) < 4 else "fragment", key)
                return None
            if not self._new_buffer(key):
                return None
            full = (prio << 46) | (dst << 32) | int.from_bytes(data[:4], "big")
            buf = _Buffer(CspHeader.from_int(full, 2), -1, 1)
            self._bufs[key] = buf
            payload = data[4:]
        else:
            got = self._bufs.get(key)
            if got is None:
                self._reject("fragment")  # fragment without BEGIN
                return None
            buf = got
            if fc != buf.remain:
                self._reject("fragment", key)  # a frame was lost
                return None
            buf.remain = (buf.remain + 1) & CFP2_FC_MASK
            payload = data
        if len(buf.data) + len(payload) > self.mtu:
            self._reject("length", key)
            return None
        buf.data += payload
        buf.last_ns = now_ns
        if not end:
            return None
        del self._bufs[key]
        assert buf.header is not None
        return CspPacket(buf.header, bytes(buf.data))
