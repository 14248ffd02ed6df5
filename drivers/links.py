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
import threading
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
from vleo_hil.clock import StopRequested, WallTimer
from vleo_hil.harness import BusSpec, DeviceSpec, Harness
from vleo_hil.zenoh_session import ZenohSettings, shared_session

Side = Literal["fsw", "device"]

#: Keys of :attr:`Link.fault_counts` (frames of the link hit by bus faults).
FAULT_COUNT_KEYS = ("dropped", "corrupted", "delayed", "babbled", "uart_frames_hit")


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
        #: the run's fault state and the fault model (simulator side; see attach_faults)
        self.faults: Any = None
        self.fault_model: Any = None
        self.fault_step_ns = 0
        #: set: the run is stopping; a link stops waiting for a slow reader (UART pty)
        self.stop_event: threading.Event | None = None
        #: what the link's bus faults did (simulator side): frames dropped, corrupted,
        #: delayed, babbled (both directions), UART bytes changed
        self.fault_counts: dict[str, int] = dict.fromkeys(FAULT_COUNT_KEYS, 0)

    def attach_faults(self, state: Any, step_ns: int, model: Any) -> None:
        """Apply the bus faults of ``state`` on this link (simulator side only;
        docs/faults.md, "Where each layer applies it"). Call before :meth:`port`.

        :param state: the run's ``sim_server.faults.FaultState``.
        :param model: the fault model's hooks (the ``sim_server.faults`` module:
            ``bus_action``, ``babble_frames``, ``uart_bytes``, ``BusFaults``,
            ``DelayLine``), handed in by the simulator: the drivers never import the
            simulator (they run on the OBC).
        """
        if self.side != "device":
            raise LinkError(f"link {self.name}: faults act on the simulator side only")
        self.faults = state
        self.fault_model = model
        self.fault_step_ns = int(step_ns)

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
        """Pump until ``rx_count >= count`` (the lockstep barrier).

        Raises :class:`~vleo_hil.clock.StopRequested` once ``stop_event`` is set.
        """
        timer = WallTimer()
        while self.rx_count < count:
            if self.stop_event is not None and self.stop_event.is_set():
                raise StopRequested  # the run is stopping: do not wait for a lost peer
            left = timeout_s - timer.elapsed_s()
            if left <= 0:
                raise LinkError(
                    f"link {self.name}: {count - self.rx_count} frame(s) missing "
                    f"(have {self.rx_count} of {count}) after {timeout_s:.0f} s"
                )
            self.pump(now_ns, timeout_s=min(left, 0.5))

    def flush(self) -> None:
        """Put every frame sent so far on the wire (batched transports)."""

    def release_held(self, now_ns: int) -> None:
        """Deliver received frames a ``bus_delay`` held until ``now_ns`` (simulator side;
        called once per tick, so they arrive even when no new frame comes)."""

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
    # a lab adapter (pcan, kvaser, slcan, gs_usb, ...): python-can opens it with the
    # harness's bitrate; a numeric channel is the adapter's index (kvaser, gs_usb)
    channel: str | int = int(spec.channel) if spec.channel.isdigit() else spec.channel
    return {"interface": spec.interface, "channel": channel, "bitrate": spec.bitrate_bps,
            "receive_own_messages": False}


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
                                        lambda: self.now_ns, harness.epoch_utc)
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
        self._faulty: _FaultyCanBus | None = None
        self._rx_line: Any = None

    def attach_faults(self, state: Any, step_ns: int, model: Any) -> None:
        super().attach_faults(state, step_ns, model)
        if self._tx_nodes:
            raise LinkError(f"link {self.name}: attach faults before opening ports")
        node_of = _cfp_src if self._version == 1 else None
        self._faulty = _FaultyCanBus(self.bus, model.BusFaults(state, self.name, step_ns,
                                                               node_of))
        # every device node sends through the faulted bus; the receiving node keeps
        # the raw bus (received frames are faulted in pump, after they are counted)
        self._rx_line = model.DelayLine()

    def port(self, device: DeviceSpec) -> DevicePort:
        if device.address is None:
            raise LinkError(f"device {device.name} on CAN bus {self.name} has no address")
        if self.side == "fsw":
            node = self._tx_nodes.setdefault(self._fsw_address, self._rx_node)
            dst = device.address
        else:
            node = self._tx_nodes.setdefault(
                device.address,
                CspNode(self._faulty if self._faulty is not None else self.bus,  # type: ignore[arg-type]
                        device.address, self._version, name=f"{self.name}.{device.name}",
                        rejects=self.rejects),
            )
            dst = self._fsw_address
        faulty = self._faulty

        def send(payload: bytes, port: int) -> int:
            n = node.send(dst, port, payload, sport=port)
            if faulty is None:
                self.tx_count += n
            return n  # faulted: counted when the frames really leave (flush)

        p = DevicePort(device, self.side, send)
        self.ports[device.name] = p
        self._by_address[device.address] = p
        return p

    def _rx_faulted(self, msg: Any, now_ns: int) -> list[Any]:
        """Received frames (already counted) after the bus faults: what the devices get."""
        assert self.faults is not None
        if msg is not None and not len(self._rx_line) and not self.faults.active(
                self.name, None, now_ns):
            return [msg]  # the usual frame: no fault on this bus, nothing held
        out = list(self._rx_line.due(now_ns))
        if msg is None:
            return out
        node = _cfp_src(msg) if self._version == 1 else None
        a = self.fault_model.bus_action(self.faults, self.name, now_ns, bytes(msg.data),
                                        node=node)
        c = self.fault_counts
        if a.verdict == "drop":
            c["dropped"] += 1
            return out
        if a.verdict == "corrupt":
            c["corrupted"] += 1
            msg = can.Message(arbitration_id=msg.arbitration_id,
                              is_extended_id=msg.is_extended_id, data=bytearray(a.data),
                              timestamp=msg.timestamp)
        if a.delay_ns > 0:
            c["delayed"] += 1
            self._rx_line.push(now_ns + a.delay_ns, msg)
            return out
        out.append(msg)
        return out

    def pump(self, now_ns: int, timeout_s: float = 0.0) -> int:
        n = 0
        self.now_ns = max(self.now_ns, now_ns)
        msg = self.bus.recv(timeout=timeout_s)
        if self.faults is not None and msg is None and len(self._rx_line):
            self._feed(self._rx_faulted(None, now_ns), now_ns)
        while msg is not None:
            n += 1
            self.rx_count += 1
            self._feed(self._rx_faulted(msg, now_ns) if self.faults is not None else [msg],
                       now_ns)
            msg = self.bus.recv(timeout=0.0)
        return n

    def release_held(self, now_ns: int) -> None:
        if self.faults is not None and len(self._rx_line):
            self._feed(self._rx_line.due(now_ns), now_ns)

    def _feed(self, msgs: list[Any], now_ns: int) -> None:
        for msg in msgs:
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

    def flush(self) -> None:
        if self._faulty is not None:
            self.tx_count += self._faulty.release(self.now_ns)
            for k, v in self._faulty.faults.counts.items():
                self.fault_counts[k] = self.fault_counts.get(k, 0) - self._faulty.reported.get(
                    k, 0) + v
            self._faulty.reported = dict(self._faulty.faults.counts)
        flush = getattr(self.bus, "flush_tx", None)
        if flush is not None:
            flush()

    def close(self) -> None:
        self.bus.shutdown()


def _cfp_src(msg: Any) -> int:
    """CSP 1.x source address of a CAN frame (for ``bus_off`` of one node)."""
    from drivers.csp.cfp import cfp1_fields

    return cfp1_fields(int(msg.arbitration_id))[0]


class _FaultyCanBus:
    """Between the CSP nodes of the simulator's devices and the CAN bus: frames sent in
    a tick are held, then put through the fault model's ``BusFaults`` (drop,
    corrupt, delay, babble) and sent by :meth:`release` (``CanLink.flush``)."""

    def __init__(self, bus: Any, faults: Any) -> None:
        self.bus = bus
        self.faults = faults
        self.pending: list[Any] = []
        self.reported: dict[str, int] = {}
        self._babbled_at: int | None = None

    def send(self, msg: Any, timeout: float | None = None) -> None:
        self.pending.append(msg)

    def release(self, now_ns: int) -> int:
        """Send the held frames as faulted at ``now_ns``; returns the frames sent."""
        frames, self.pending = self.pending, []
        babble = self._babbled_at != now_ns  # junk once per tick, however often flushed
        self._babbled_at = now_ns
        out = self.faults.outgoing(now_ns, frames, babble=babble)
        for m in out:
            self.bus.send(m)
        return len(out)


class ZenohLink(Link):
    """Device payloads on Zenoh keys ``vleo/link/<bus>/<device>/{up,down}``."""

    def __init__(self, spec: BusSpec, side: Side, rejects: RejectCounters,
                 settings: ZenohSettings) -> None:
        super().__init__(spec, side, rejects)
        self._session = shared_session(settings)
        self._queue: queue.SimpleQueue[tuple[str, bytes]] = queue.SimpleQueue()
        self._subs: list[zenoh.Subscriber] = []
        self._pubs: list[zenoh.Publisher] = []
        self._tx_pubs: dict[str, zenoh.Publisher] = {}
        self._line: Any = None
        self._babbled_at: int | None = None

    def attach_faults(self, state: Any, step_ns: int, model: Any) -> None:
        super().attach_faults(state, step_ns, model)
        self._line = model.DelayLine()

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
            data = bytes([port & 0xFF]) + payload
            if self.faults is not None:
                a = self.fault_model.bus_action(self.faults, self.name, self.now_ns, data,
                                                node=addr)
                passed = self._fault_verdict(a, data, pub)
                if passed is None:
                    return 0
                data = passed
            pub.put(data)
            self.tx_count += 1
            return 1

        self._tx_pubs[device.name] = pub
        p = DevicePort(device, self.side, send)
        self.ports[device.name] = p
        return p

    def _fault_verdict(self, a: Any, data: bytes, item: Any) -> bytes | None:
        """Count a fault verdict; returns the bytes to pass now (None: dropped or held)."""
        c = self.fault_counts
        if a.verdict == "drop":
            c["dropped"] += 1
            return None
        if a.verdict == "corrupt":
            c["corrupted"] += 1
            data = a.data
        if a.delay_ns > 0:
            c["delayed"] += 1
            self._line.push(self.now_ns + a.delay_ns, (item, data))
            return None
        return data

    def advance(self, now_ns: int, flush: bool = False) -> int:
        self.now_ns = now_ns
        return 0

    def flush(self) -> None:
        """Faulted: send the delayed messages now due and the babbling node's junk."""
        if self.faults is None:
            return
        babble_frames = self.fault_model.babble_frames

        for item, data in self._line.due(self.now_ns):
            if isinstance(item, str):  # a delayed received message
                self._deliver(item, data)
            else:
                item.put(data)
                self.tx_count += 1
        if self._babbled_at != self.now_ns and self._tx_pubs:
            self._babbled_at = self.now_ns
            pubs = list(self._tx_pubs.values())
            for i, (_, _, junk) in enumerate(babble_frames(self.faults, self.name, self.now_ns,
                                                           self.fault_step_ns)):
                pubs[i % len(pubs)].put(junk)
                self.tx_count += 1
                self.fault_counts["babbled"] += 1

    def release_held(self, now_ns: int) -> None:
        if self.faults is None or not len(self._line):
            return
        keep = []
        for item, data in self._line.due(now_ns):
            if isinstance(item, str):
                self._deliver(item, data)
            else:
                keep.append((item, data))  # a held outgoing message: sent by flush
        for item, data in keep:
            self._line.push(now_ns, (item, data))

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
            n += 1
            self.rx_count += 1
            name, data = item
            if self.faults is not None:
                a = self.fault_model.bus_action(self.faults, self.name, self.now_ns, data)
                passed = self._fault_verdict(a, data, name)
                if passed is not None:
                    self._deliver(name, passed)
            else:
                self._deliver(name, data)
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
    faults: Any = None, step_ns: int | None = None, fault_model: Any = None,
) -> dict[str, Link]:
    """Open every bus of the harness that has a device on it, for one side.

    :param can_log_dir: if given, every CAN frame sent and received is written
        to ``<dir>/<bus>.asc`` with simulation-time stamps.
    :param faults: the run's fault state (simulator side): each link applies its bus
        or UART faults through ``fault_model`` (:meth:`Link.attach_faults`; ``step_ns``
        default the harness's).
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
            if faults is not None:
                if fault_model is None:
                    raise LinkError("open_links: faults need their fault_model")
                link.attach_faults(faults, step_ns if step_ns is not None else harness.step_ns,
                                   fault_model)
            links[name] = link
    except BaseException:
        for opened in links.values():
            opened.close()
        raise
    return links
