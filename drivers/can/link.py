"""A CAN bus of the harness carrying CSP packets (the ``can`` link backend).

Any python-can interface: the Zenoh-carried bus (``interface = "zenoh"``, batched: a
tick's frames travel as one Zenoh sample), SocketCAN, python-can's ``virtual`` bus or a
lab adapter. ``tx_count`` / ``rx_count`` count CAN frames.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Self

import can

from drivers.can.zenoh_bus import RawFrame
from drivers.canlog import CanRecorder
from drivers.csp.node import CspNode
from drivers.errors import RejectCounters
from drivers.links import DevicePort, Link, LinkContext, LinkError, Packet, Side
from vleo_hil.harness import BusSpec, DeviceSpec, Harness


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
    """A CAN bus of the harness carrying CSP packets.

    Seams for a subclass that stands between the CSP nodes and the wire (the simulator's
    faulted link): :meth:`_device_tx_bus` (what the device nodes send on),
    :meth:`_sent` (counting a packet's frames), :meth:`_accept` (a received frame,
    already counted, to the frames the ports get) and :meth:`_idle` (a pump that read
    nothing).
    """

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
        self._flush_tx = getattr(self.bus, "flush_tx", None)
        # the batch read of the Zenoh-carried bus: no can.Message per received frame
        self._recv_raw = (self.bus.recv_raw if getattr(type(self.bus), "recv_raw", None)
                          is not None and not self.bus.filters else None)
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

    @classmethod
    def open(cls, spec: BusSpec, side: Side, ctx: LinkContext) -> Self:
        return cls(spec, side, ctx.harness, ctx.rejects, ctx.zenoh_endpoint,
                   csp_version=ctx.csp_version, log_dir=ctx.can_log_dir)

    # ------------------------------------------------------------------ seams
    def _device_tx_bus(self) -> Any:
        """The bus the simulator's device nodes send on."""
        return self.bus

    def _sent(self, frames: int) -> None:
        """A packet went out as ``frames`` CAN frames."""
        self.tx_count += frames

    def _accept(self, msg: can.Message | None, now_ns: int) -> list[can.Message]:
        """The frames the ports get for one received frame (already counted)."""
        return [msg] if msg is not None else []

    def _accept_raw(self, frames: list[RawFrame], now_ns: int) -> list[RawFrame]:
        """:meth:`_accept` for a batch of raw frames (already counted)."""
        return frames

    def _idle(self, now_ns: int) -> None:
        """A pump found nothing waiting."""

    # ------------------------------------------------------------------ ports
    def port(self, device: DeviceSpec) -> DevicePort:
        if device.address is None:
            raise LinkError(f"device {device.name} on CAN bus {self.name} has no address")
        if self.side == "fsw":
            node = self._tx_nodes.setdefault(self._fsw_address, self._rx_node)
            dst = device.address
        else:
            node = self._tx_nodes.setdefault(
                device.address,
                CspNode(self._device_tx_bus(), device.address, self._version,
                        name=f"{self.name}.{device.name}", rejects=self.rejects),
            )
            dst = self._fsw_address
        sent = self._sent

        def send(payload: bytes, port: int) -> int:
            n = node.send(dst, port, payload, sport=port)
            sent(n)
            return n

        p = DevicePort(device, self.side, send)
        self.ports[device.name] = p
        self._by_address[device.address] = p
        return p

    def pump(self, now_ns: int, timeout_s: float = 0.0) -> int:
        self.now_ns = max(self.now_ns, now_ns)
        if self._recv_raw is not None:
            return self._pump_raw(now_ns, timeout_s)
        n = 0
        msg = self.bus.recv(timeout=timeout_s)
        if msg is None:
            self._idle(now_ns)
        while msg is not None:
            n += 1
            self.rx_count += 1
            self._feed(self._accept(msg, now_ns), now_ns)
            msg = self.bus.recv(timeout=0.0)
        return n

    def _pump_raw(self, now_ns: int, timeout_s: float) -> int:
        assert self._recv_raw is not None
        frames = self._recv_raw(timeout_s)
        if not frames:
            self._idle(now_ns)
            return 0
        self.rx_count += len(frames)
        feed = self._rx_node.feed_raw
        for arb, flags, _, _, data in self._accept_raw(frames, now_ns):
            self._dispatch(feed(arb, flags, data, now_ns))
        return len(frames)

    def _dispatch(self, packets: list[Any]) -> None:
        for pkt in packets:
            h = pkt.header
            if self.side == "fsw":
                port = self._by_address.get(h.src)
            else:
                port = self._by_address.get(h.dst) if h.src == self._fsw_address else None
            if port is None:
                self.rejects.count(f"{self.name}.csp", "address")
                continue
            port.inbox.append(Packet(pkt.payload, h.dport, port.device.name))

    def _feed(self, msgs: list[can.Message], now_ns: int) -> None:
        for msg in msgs:
            self._dispatch(self._rx_node.feed(msg, now_ns))

    def flush(self) -> None:
        if self._flush_tx is not None:
            self._flush_tx()

    def close(self) -> None:
        self.bus.shutdown()
