"""Device payloads on Zenoh keys (the ``zenoh`` link backend).

Each device has ``vleo/link/<bus>/<device>/up`` (device to FSW) and ``.../down`` (FSW to
device); a message is the port number byte and the payload. The messages sent between
two flushes (a tick's, in lockstep) travel as one Zenoh sample per device and direction,
as the CAN bus's ``tx_batch`` does: each message as ``u16 length (little endian) |
message``. ``tx_count`` / ``rx_count`` count messages, not samples; a sample that does
not split into whole messages is counted as a ``length`` reject and dropped.
"""

from __future__ import annotations

import queue
import struct
from typing import Self

import zenoh

from drivers.errors import RejectCounters
from drivers.links import DevicePort, Link, LinkContext, Packet, Side
from vleo_hil.harness import BusSpec, DeviceSpec
from vleo_hil.zenoh_session import ZenohSettings, shared_session

_LEN = struct.Struct("<H")


class ZenohLink(Link):
    """Device payloads on Zenoh keys ``vleo/link/<bus>/<device>/{up,down}``.

    Seams for a subclass between the ports and the wire (the simulator's faulted link):
    :meth:`_transmit` (one outgoing message) and :meth:`_received` (one incoming message,
    already counted).
    """

    def __init__(self, spec: BusSpec, side: Side, rejects: RejectCounters,
                 settings: ZenohSettings) -> None:
        super().__init__(spec, side, rejects)
        self._session = shared_session(settings)
        self._queue: queue.SimpleQueue[tuple[str, bytes]] = queue.SimpleQueue()
        self._subs: list[zenoh.Subscriber] = []
        self._pubs: list[zenoh.Publisher] = []
        self._tx_pubs: dict[str, zenoh.Publisher] = {}
        #: per publisher, the messages sent since the last flush (one sample at the flush)
        self._pending: dict[zenoh.Publisher, list[bytes]] = {}

    @classmethod
    def open(cls, spec: BusSpec, side: Side, ctx: LinkContext) -> Self:
        return cls(spec, side, ctx.rejects, ctx.settings)

    def port(self, device: DeviceSpec) -> DevicePort:
        base = f"vleo/link/{self.name}/{device.name}"
        rx_key, tx_key = (f"{base}/up", f"{base}/down") if self.side == "fsw" else (
            f"{base}/down", f"{base}/up")
        pub = self._session.declare_publisher(
            tx_key, reliability=zenoh.Reliability.RELIABLE,
            congestion_control=zenoh.CongestionControl.BLOCK)
        name = device.name
        self._subs.append(self._session.declare_subscriber(
            rx_key, lambda s: self._queue.put((name, bytes(s.payload)))))
        self._pubs.append(pub)
        addr = device.address

        def send(payload: bytes, port: int) -> int:
            return self._transmit(pub, bytes([port & 0xFF]) + payload, addr)

        self._tx_pubs[device.name] = pub
        p = DevicePort(device, self.side, send)
        self.ports[device.name] = p
        return p

    def _transmit(self, pub: zenoh.Publisher, data: bytes, node: int | None) -> int:
        """Send one message (port byte + payload) with the next flush; returns messages."""
        if len(data) > 0xFFFF:
            self.rejects.count(f"{self.name}.zenoh", "length")
            return 0
        self._pending.setdefault(pub, []).append(_LEN.pack(len(data)) + data)
        self.tx_count += 1
        return 1

    def flush(self) -> None:
        """Publish each device's messages since the last flush as one sample."""
        for pub, msgs in self._pending.items():
            if msgs:
                pub.put(b"".join(msgs))
                msgs.clear()

    def _received(self, name: str, data: bytes) -> None:
        self._deliver(name, data)

    def _deliver(self, name: str, data: bytes) -> None:
        if len(data) < 1:
            self.rejects.count(f"{self.name}.zenoh", "length")
        else:
            self.ports[name].inbox.append(Packet(data[1:], data[0], name))

    def pump(self, now_ns: int, timeout_s: float = 0.0) -> int:
        n = 0
        self.now_ns = max(self.now_ns, now_ns)
        try:
            item = self._queue.get(timeout=timeout_s) if timeout_s > 0 else self._queue.get_nowait()
        except queue.Empty:
            return 0
        while True:
            name, sample = item
            for data in self._split(sample):
                n += 1
                self.rx_count += 1
                self._received(name, data)
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                return n

    def _split(self, sample: bytes) -> list[bytes]:
        out, pos = [], 0
        while pos < len(sample):
            if len(sample) - pos < _LEN.size:
                break
            (n,) = _LEN.unpack_from(sample, pos)
            pos += _LEN.size
            if len(sample) - pos < n:
                break
            out.append(sample[pos:pos + n])
            pos += n
        else:
            return out
        self.rejects.count(f"{self.name}.zenoh", "length")  # a sample cut short: all of it
        return []

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        for p in self._pubs:
            p.undeclare()
