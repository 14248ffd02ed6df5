"""A CSP node on any python-can bus: fragmenting sender and reassembling receiver.

``CspNode(bus, address, version=1, crc=False)``:

- :meth:`CspNode.send` builds the CSP header, optionally appends a CRC32-C,
  fragments the packet (:mod:`drivers.csp.cfp`) and sends 29-bit extended CAN
  frames on the bus;
- :meth:`CspNode.feed` takes one received ``can.Message`` and the simulation
  time ``now_ns`` and returns the packets it completed that are addressed to
  this node (or broadcast); bad frames are counted in :attr:`CspNode.rejects`;
- :meth:`CspNode.expire` drops packets whose fragments stopped coming.

The node never reads the wall clock and never raises on bad input.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial

import can

from drivers.csp.cfp import (
    CSP_CAN_MTU,
    DEFAULT_MAX_BUFFERS,
    DEFAULT_TIMEOUT_NS,
    Reassembler,
    cfp1_fields,
    cfp2_fields,
    fragment_v1,
    fragment_v2,
)
from drivers.csp.crc32c import crc32c
from drivers.csp.header import BROADCAST, FLAG_CRC32, MAX_ADDRESS, PRIO_NORM, CspHeader, CspPacket
from drivers.errors import DecodeError, RejectCounters


def check_crc(pkt: CspPacket, required: bool) -> CspPacket:
    """Verify and strip the CRC32-C of a packet that carries the CRC32 flag.

    :param required: reject packets without the flag.
    :raises DecodeError: ``crc`` on a mismatch or a missing CRC, ``length`` if too short.
    """
    if not pkt.header.flags & FLAG_CRC32:
        if required:
            raise DecodeError("crc", "CRC32 required but the packet has none")
        return pkt
    data = pkt.payload
    # An empty payload with a CRC is refused too: the CRC32-C of nothing is 0, so a packet
    # cut short to four zero bytes (CSP 2.x frames carry no length; one flipped END bit
    # does it) would otherwise pass as valid. No device here sends an empty packet.
    if len(data) <= 4:
        raise DecodeError("length", f"{len(data)}-byte packet: no payload beside its CRC32")
    if crc32c(data[:-4]) != int.from_bytes(data[-4:], "big"):
        raise DecodeError("crc", "CRC32-C mismatch")
    return CspPacket(pkt.header, data[:-4])


def frame_sender(bus: can.BusABC) -> Callable[[int, bytes], None]:
    """What sends one extended CSP frame ``(can_id, data)`` on ``bus``: the bus's own
    ``send_raw`` where its class has one (the Zenoh-carried bus: no ``can.Message`` per
    frame), else a ``can.Message`` through ``bus.send`` (any python-can bus, a recorder)."""
    raw = getattr(type(bus), "send_raw", None)
    if raw is not None:
        return partial(raw, bus)

    def send(can_id: int, data: bytes) -> None:
        bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=True,
                             dlc=len(data)))

    return send


class CspNode:
    """One CSP endpoint on a CAN bus.

    :param bus: any ``can.BusABC`` (virtual, socketcan, the Zenoh-carried bus, ...).
    :param address: this node's CSP address (0..31 for 1.x, 0..16383 for 2.x).
    :param version: CSP header version, 1 (default, CFP) or 2 (CFP2).
    :param crc: append a CRC32-C to every packet sent and require it on every
        packet received.
    :param promiscuous: also return packets addressed to other nodes.
    :param timeout_ns: drop a half-received packet this long after its last frame.
    :param name: name under which rejects are counted.
    """

    def __init__(
        self,
        bus: can.BusABC,
        address: int,
        version: int = 1,
        crc: bool = False,
        *,
        promiscuous: bool = False,
        timeout_ns: int = DEFAULT_TIMEOUT_NS,
        max_buffers: int = DEFAULT_MAX_BUFFERS,
        name: str | None = None,
        rejects: RejectCounters | None = None,
    ) -> None:
        if version not in (1, 2):
            raise ValueError(f"CspNode: version must be 1 or 2, got {version!r}")
        amax = MAX_ADDRESS[version]
        if isinstance(address, bool) or not isinstance(address, int) or not 0 <= address < amax:
            raise ValueError(
                f"CspNode: address {address!r} outside 0..{amax - 1} for CSP {version}.x "
                f"({amax} is broadcast)"
            )
        self.bus = bus
        self.address = address
        self.version = version
        self.crc = crc
        self.promiscuous = promiscuous
        self.name = name if name is not None else f"csp{address}"
        self.rejects = rejects if rejects is not None else RejectCounters()
        self._rx = Reassembler(
            version, self.rejects, self.name, timeout_ns=timeout_ns, max_buffers=max_buffers
        )
        self._send_frame = frame_sender(bus)
        self._headers: dict[tuple[int, int, int, int], CspHeader] = {}
        self._ident = 0  # CFP 1.x 10-bit identifier / CFP2 2-bit packet counter
        self.frames_tx = 0
        self.frames_rx = 0
        self.packets_tx = 0
        self.packets_rx = 0

    # ------------------------------------------------------------------ transmit

    def frames_for(
        self, dst: int, dport: int, payload: bytes, sport: int = 0, prio: int = PRIO_NORM
    ) -> list[can.Message]:
        """The CAN frames :meth:`send` would put on the bus (advances the packet counter)."""
        return [
            can.Message(arbitration_id=cid, data=fd, is_extended_id=True, dlc=len(fd))
            for cid, fd in self.raw_frames_for(dst, dport, payload, sport, prio)
        ]

    def raw_frames_for(
        self, dst: int, dport: int, payload: bytes, sport: int = 0, prio: int = PRIO_NORM
    ) -> list[tuple[int, bytes]]:
        """:meth:`frames_for` as ``(extended CAN id, data)`` pairs."""
        key = (prio, dst, dport, sport)
        header = self._headers.get(key)
        if header is None:  # validated once per (prio, dst, dport, sport): headers are frozen
            flags = FLAG_CRC32 if self.crc else 0
            header = CspHeader(prio, self.address, dst, dport, sport, flags, self.version)
            if len(self._headers) < 4096:
                self._headers[key] = header
        data = bytes(payload)
        if self.crc:
            if not data:
                raise ValueError("CspNode.send: an empty packet cannot carry a CRC32 "
                                 "(receivers refuse it, see check_crc)")
            data += crc32c(data).to_bytes(4, "big")
        if len(data) > CSP_CAN_MTU:
            raise ValueError(
                f"CspNode.send: payload of {len(payload)} bytes (+CRC) exceeds "
                f"the MTU {CSP_CAN_MTU}"
            )
        if self.version == 1:
            raw = fragment_v1(header, data, self._ident)
            self._ident = (self._ident + 1) & 0x3FF
        else:
            raw = fragment_v2(header, data, self.address, self._ident)
            self._ident = (self._ident + 1) & 0x3
        return raw

    def send(
        self, dst: int, dport: int, payload: bytes, sport: int = 0, prio: int = PRIO_NORM
    ) -> int:
        """Send one CSP packet; return the number of CAN frames sent.

        :param dst: destination node address.
        :param dport: destination port (0..63).
        :param payload: packet data (at most 256 bytes, 252 with ``crc``).
        :param sport: source port (0..63).
        :param prio: CSP priority 0 (critical) .. 3 (low).
        """
        frames = self.raw_frames_for(dst, dport, payload, sport, prio)
        send = self._send_frame
        for cid, fd in frames:
            send(cid, fd)
        self.frames_tx += len(frames)
        self.packets_tx += 1
        return len(frames)

    # ------------------------------------------------------------------ receive

    def _for_me(self, can_id: int) -> bool:
        if self.promiscuous:
            return True
        dst = cfp1_fields(can_id)[1] if self.version == 1 else cfp2_fields(can_id)[1]
        return dst in (self.address, BROADCAST[self.version])

    def feed(self, frame: can.Message, now_ns: int) -> list[CspPacket]:
        """Process one received CAN frame at simulation time ``now_ns``.

        Returns the packets completed by this frame that are addressed to this
        node (empty list most of the time). Frames for other nodes are ignored
        silently (as a CAN acceptance filter would); malformed ones are counted.
        """
        self.expire(now_ns)
        if frame.is_error_frame or frame.is_remote_frame:
            return []
        if not frame.is_extended_id:
            self.rejects.count(self.name, "address")  # CSP uses 29-bit identifiers only
            return []
        if getattr(frame, "is_fd", False) and len(frame.data) > 8:
            self.rejects.count(self.name, "length")
            return []
        return self._feed_data(int(frame.arbitration_id), bytes(frame.data), now_ns)

    def feed_raw(self, can_id: int, flags: int, data: bytes, now_ns: int) -> list[CspPacket]:
        """:meth:`feed` for a frame given as its CAN id, flag bits (those of
        :mod:`drivers.can.zenoh_bus`: 1 extended, 2 remote, 4 error, 8 FD) and data."""
        self.expire(now_ns)
        if flags & 0x6:  # error or remote frame
            return []
        if not flags & 0x1:
            self.rejects.count(self.name, "address")  # CSP uses 29-bit identifiers only
            return []
        if flags & 0x8 and len(data) > 8:
            self.rejects.count(self.name, "length")
            return []
        return self._feed_data(can_id, data, now_ns)

    def _feed_data(self, can_id: int, data: bytes, now_ns: int) -> list[CspPacket]:
        if not self._for_me(can_id):
            return []
        self.frames_rx += 1
        pkt = self._rx.feed(can_id, data, now_ns)
        if pkt is None:
            return []
        pkt = self._check_crc(pkt)
        if pkt is None:
            return []
        if not self.promiscuous and pkt.dst not in (self.address, BROADCAST[self.version]):
            self.rejects.count(self.name, "address")  # CFP dst and CSP dst disagree
            return []
        self.packets_rx += 1
        return [pkt]

    def _check_crc(self, pkt: CspPacket) -> CspPacket | None:
        try:
            return check_crc(pkt, self.crc)
        except DecodeError as exc:
            self.rejects.count(self.name, exc.reason)
            return None

    def expire(self, now_ns: int) -> int:
        """Drop half-received packets older than the timeout; return how many."""
        return self._rx.expire(now_ns)

    @property
    def pending(self) -> int:
        """Packets currently half-received."""
        return self._rx.pending

    def poll(self, now_ns: int, timeout_s: float = 0.0) -> list[CspPacket]:
        """Read every frame waiting on the bus (non-blocking by default) and feed it."""
        out: list[CspPacket] = []
        msg = self.bus.recv(timeout=timeout_s)
        while msg is not None:
            out.extend(self.feed(msg, now_ns))
            msg = self.bus.recv(timeout=0.0)
        return out
