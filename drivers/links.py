"""Links and device ports: how device payloads travel, whatever the bus.

A *link* is one bus of the harness (a CAN bus through python-can, a Zenoh
message link, later UARTs). A *device port* is one device's packet channel on
its link, seen from one side (``"fsw"``: the flight computer talking to the
device; ``"device"``: the emulated device talking to the flight computer).
Codecs produce and consume payload bytes; the port carries them:

* CAN: a CSP packet between the device's node address and the flight
  computer's (``drivers.csp``), fragmented into 29-bit CAN frames;
* Zenoh: the payload on ``vleo/link/<bus>/<device>/up`` (device to FSW) or
  ``.../down`` (FSW to device);
* UART: the device's framed byte stream on a pty, a serial port or Zenoh,
  paced at the baud rate on the simulator side (:mod:`drivers.uart.link`).

Every link counts what it has sent and received (``tx_count`` / ``rx_count``:
CAN frames, Zenoh messages, UART bytes); the lockstep barrier uses these
counts so that each side processes exactly the traffic of a tick, whatever the
transport's timing. :meth:`Link.advance` tells a link the simulation time
(pacing, log time stamps) before anything is sent for that time.
"""

from __future__ import annotations

import queue
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import can
import zenoh

from drivers.canlog import CanRecorder
from drivers.csp.node import CspNode
from drivers.errors import RejectCounters
from vleo_hil.clock import WallTimer
from vleo_hil.harness import BusSpec, DeviceSpec, Harness
from vleo_hil.zenoh_session import ZenohSettings, shared_session

Side = Literal["fsw", "device"]


class LinkError(RuntimeError):
    """A link could not be opened or a barrier was not met."""


@dataclass(frozen=True, slots=True)
class Packet:
    """One received device packet."""

    payload: bytes
    port: int
    src: str


class DevicePort:
    """One device's packet channel on a link, from one side."""

    def __init__(self, device: DeviceSpec, side: Side, send: Callable[[bytes, int], int]) -> None:
        self.device = device
        self.side = side
        self._send = send
        self.inbox: deque[Packet] = deque()

    def send(self, payload: bytes, port: int = 7) -> None:
        """Send one packet to the other side."""
        self._send(payload, port)

    def receive(self) -> list[Packet]:
        """Every packet received since the last call, in order."""
        out = list(self.inbox)
        self.inbox.clear()
        return out


class Link:
    """Base of every link: counts, pumping, ports."""

    def __init__(self, spec: BusSpec, side: Side, rejects: RejectCounters) -> None:
        self.spec = spec
        self.name = spec.name
        self.side = side
        self.rejects = rejects
        self.tx_count = 0
        self.rx_count = 0
        self.now_ns = 0
        self.ports: dict[str, DevicePort] = {}

    def port(self, device: DeviceSpec) -> DevicePort:
        raise NotImplementedError

    def advance(self, now_ns: int, flush: bool = False) -> int:
        """Simulation time is now ``now_ns``: release paced traffic due by then.

        ``flush`` releases everything still queued (the last tick of a run).
        Returns the units released (0 for unpaced links).
        """
        self.now_ns = now_ns
        return 0

    def pump(self, now_ns: int, timeout_s: float = 0.0) -> int:
        """Move every waiting frame into the ports' inboxes; return frames read.

        Waits up to ``timeout_s`` for the first frame when none is waiting.
        """
        raise NotImplementedError

    def wait_rx(self, count: int, now_ns: int, timeout_s: float) -> None:
        """Pump until ``rx_count >= count`` (the lockstep barrier)."""
        timer = WallTimer()
        while self.rx_count < count:
            left = timeout_s - timer.elapsed_s()
            if left <= 0:
                raise LinkError(
                    f"link {self.name}: {count - self.rx_count} frame(s) missing "
                    f"(have {self.rx_count} of {count}) after {timeout_s:.0f} s"
                )
            self.pump(now_ns, timeout_s=min(left, 0.5))

    def flush(self) -> None:
        """Put every frame sent so far on the wire (batched transports)."""

    def close(self) -> None:
        pass


def _can_kwargs(spec: BusSpec, zenoh_endpoint: str) -> dict[str, Any]:
    if spec.interface == "zenoh":
        # Batched: a tick's frames travel as one Zenoh sample (flushed by Link.flush).
        return {"interface": "zenoh", "channel": spec.channel, "zenoh_endpoint": zenoh_endpoint,
                "tx_batch": True}
    if spec.interface == "socketcan":
        return {"interface": "socketcan", "channel": spec.channel, "receive_own_messages": False}
    if spec.interface == "virtual":
        return {"interface": "virtual", "channel": spec.channel, "receive_own_messages": False}
    raise LinkError(f"bus {spec.name}: unsupported CAN interface {spec.interface!r}")


class CanLink(Link):
    """A CAN bus of the harness carrying CSP packets."""

    def __init__(
        self, spec: BusSpec, side: Side, harness: Harness, rejects: RejectCounters,
        zenoh_endpoint: str, bus: can.BusABC | None = None, csp_version: int = 1,
        log_dir: Path | None = None,
    ) -> None:
        super().__init__(spec, side, rejects)
        try:
            raw = bus if bus is not None else can.Bus(**_can_kwargs(spec, zenoh_endpoint))
        except (OSError, can.CanError, ValueError) as exc:
            raise LinkError(f"bus {spec.name}: cannot open {spec.interface} channel "
                            f"{spec.channel!r}: {exc}") from None
        self.recorder: CanRecorder | None = None
        if log_dir is not None:
            self.recorder = CanRecorder(raw, Path(log_dir) / f"{spec.name}.asc",
                                        lambda: self.now_ns)
            self.bus: Any = self.recorder
        else:
            self.bus = raw
        self._fsw_address = harness.fsw_address
        self._version = csp_version
        # Receiving side: the FSW node accepts packets addressed to it; the
        # simulator hosts every device node, so it listens promiscuously and
        # dispatches by destination address.
        if side == "fsw":
            self._rx_node = CspNode(self.bus, harness.fsw_address, csp_version,
                                    name=f"{spec.name}.fsw", rejects=rejects)
        else:
            self._rx_node = CspNode(self.bus, harness.fsw_address, csp_version, promiscuous=True,
                                    name=f"{spec.name}.devices", rejects=rejects)
        self._tx_nodes: dict[int, CspNode] = {}
        self._by_address: dict[int, DevicePort] = {}

    def port(self, device: DeviceSpec) -> DevicePort:
        if device.address is None:
            raise LinkError(f"device {device.name} on CAN bus {self.name} has no address")
        if self.side == "fsw":
            node = self._tx_nodes.setdefault(self._fsw_address, self._rx_node)
            dst = device.address
        else:
            node = self._tx_nodes.setdefault(
                device.address,
                CspNode(self.bus, device.address, self._version, name=f"{self.name}.{device.name}",
                        rejects=self.rejects),
            )
            dst = self._fsw_address

        def send(payload: bytes, port: int) -> int:
            n = node.send(dst, port, payload, sport=port)
            self.tx_count += n
            return n

        p = DevicePort(device, self.side, send)
        self.ports[device.name] = p
        self._by_address[device.address] = p
        return p

    def pump(self, now_ns: int, timeout_s: float = 0.0) -> int:
        n = 0
        self.now_ns = max(self.now_ns, now_ns)
        msg = self.bus.recv(timeout=timeout_s)
        while msg is not None:
            n += 1
            self.rx_count += 1
            for pkt in self._rx_node.feed(msg, now_ns):
                h = pkt.header
                if self.side == "fsw":
                    port = self._by_address.get(h.src)
                else:
                    port = self._by_address.get(h.dst) if h.src == self._fsw_address else None
                if port is None:
                    self.rejects.count(f"{self.name}.csp", "address")
                    continue
                port.inbox.append(Packet(pkt.payload, h.dport, port.device.name))
            msg = self.bus.recv(timeout=0.0)
        return n

    def flush(self) -> None:
        flush = getattr(self.bus, "flush_tx", None)
        if flush is not None:
            flush()

    def close(self) -> None:
        self.bus.shutdown()


class ZenohLink(Link):
    """Device payloads on Zenoh keys ``vleo/link/<bus>/<device>/{up,down}``."""

    def __init__(self, spec: BusSpec, side: Side, rejects: RejectCounters,
                 settings: ZenohSettings) -> None:
        super().__init__(spec, side, rejects)
        self._session = shared_session(settings)
        self._queue: queue.SimpleQueue[tuple[str, bytes]] = queue.SimpleQueue()
        self._subs: list[zenoh.Subscriber] = []
        self._pubs: list[zenoh.Publisher] = []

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

        def send(payload: bytes, port: int) -> int:
            pub.put(bytes([port & 0xFF]) + payload)
            self.tx_count += 1
            return 1

        p = DevicePort(device, self.side, send)
        self.ports[device.name] = p
        return p

    def pump(self, now_ns: int, timeout_s: float = 0.0) -> int:
        n = 0
        try:
            item = self._queue.get(timeout=timeout_s) if timeout_s > 0 else self._queue.get_nowait()
        except queue.Empty:
            return 0
        while True:
            n += 1
            self.rx_count += 1
            name, data = item
            if len(data) < 1:
                self.rejects.count(f"{self.name}.zenoh", "length")
            else:
                self.ports[name].inbox.append(Packet(data[1:], data[0], name))
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                return n

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        for p in self._pubs:
            p.undeclare()


def open_links(
    harness: Harness, side: Side, settings: ZenohSettings, rejects: RejectCounters,
    csp_version: int = 1, can_log_dir: Path | None = None,
) -> dict[str, Link]:
    """Open every bus of the harness that has a device on it, for one side.

    :param can_log_dir: if given, every CAN frame sent and received is written
        to ``<dir>/<bus>.asc`` with simulation-time stamps.
    """
    from drivers.uart.link import UartLink

    links: dict[str, Link] = {}
    endpoint = (settings.connect or settings.listen)[0]
    try:
        for name, spec in harness.buses.items():
            if not harness.devices_on(name):
                continue
            link: Link
            if spec.type == "can":
                link = CanLink(spec, side, harness, rejects, endpoint, csp_version=csp_version,
                               log_dir=can_log_dir)
            elif spec.type == "zenoh":
                link = ZenohLink(spec, side, rejects, settings)
            elif spec.type == "uart":
                link = UartLink(spec, side, rejects, endpoint, settings)
            else:
                raise LinkError(f"bus {name}: type {spec.type!r} is not supported")
            links[name] = link
    except BaseException:
        for opened in links.values():
            opened.close()
        raise
    return links
