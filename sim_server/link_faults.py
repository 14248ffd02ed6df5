"""The simulator's links with its bus and line faults (docs/faults.md, "Where each layer
applies it").

The drivers' links (:mod:`drivers.links`) carry no fault injection: they run on the OBC.
The simulator opens its side of every bus with the subclasses below instead
(``open_links(..., backends=fault_backends(state, step_ns))``), which stand at the
drivers' seams between the ports and the wire:

* CAN: the device nodes' frames of a tick are held and put through
  :class:`~sim_server.faults.BusFaults` at the flush (drop, corrupt, delay, babble);
  received frames are counted first (the barrier counts what the FSW sent), then faulted;
* Zenoh: each message through :func:`~sim_server.faults.bus_action`, both directions,
  delayed ones held on a :class:`~sim_server.faults.DelayLine`; babble at the flush;
* UART: the framed bytes through :func:`~sim_server.faults.uart_bytes`.

``fault_counts`` says what the faults did on each link (the run summary's ``bus_faults``).
"""

from __future__ import annotations

from typing import Any

import can
import zenoh

from drivers.can.link import CanLink
from drivers.can.zenoh_bus import RawFrame, message_of
from drivers.csp.cfp import cfp1_fields
from drivers.csp.node import frame_sender
from drivers.links import Link, LinkContext, LinkError, LinkFactory, Side
from drivers.uart.link import UartLink
from drivers.zenoh_link import ZenohLink
from sim_server.faults import (
    BusAction,
    BusFaults,
    DelayLine,
    FaultState,
    babble_frames,
    bus_action,
    uart_bytes,
)
from vleo_hil.harness import BusSpec

#: Keys of ``fault_counts`` (frames of the link hit by bus faults).
FAULT_COUNT_KEYS = ("dropped", "corrupted", "delayed", "babbled", "uart_frames_hit")


def _cfp_src(msg: Any) -> int:
    """CSP 1.x source address of a CAN frame (for ``bus_off`` of one node)."""
    return cfp1_fields(int(msg.arbitration_id))[0]


def fault_counts(link: Link) -> dict[str, int]:
    """What the faults did on ``link`` (empty for a link without fault hooks)."""
    return dict(getattr(link, "fault_counts", {}))


class _HeldFrames:
    """Between the CSP nodes of the simulator's devices and the CAN bus: frames sent in
    a tick are held, then put through ``BusFaults`` and sent by :meth:`release`."""

    def __init__(self, bus: Any, faults: BusFaults) -> None:
        self.bus = bus
        self.faults = faults
        #: the CSP nodes' frames of this tick, as (extended CAN id, data)
        self.pending: list[tuple[int, bytes]] = []
        self.reported: dict[str, int] = {}
        self._babbled_at: int | None = None
        self._send_frame: Any = frame_sender(bus)

    def send_raw(self, arbitration_id: int, data: bytes) -> None:
        self.pending.append((arbitration_id, data))

    def release(self, now_ns: int) -> int:
        """Send the held frames as faulted at ``now_ns``; returns the frames sent."""
        frames, self.pending = self.pending, []
        babble = self._babbled_at != now_ns  # junk once per tick, however often flushed
        self._babbled_at = now_ns
        bf = self.faults
        if not len(bf.line) and not bf.state.active(bf.bus, None, now_ns):
            for cid, data in frames:  # the usual tick: no fault on this bus, nothing held
                self._send_frame(cid, data)
            return len(frames)
        out = bf.outgoing(now_ns, [can.Message(arbitration_id=cid, data=data,
                                               is_extended_id=True, dlc=len(data))
                                   for cid, data in frames], babble=babble)
        for m in out:
            self.bus.send(m)
        return len(out)


def _raw_of(msg: can.Message) -> RawFrame:
    """A ``can.Message`` as the raw frame of :mod:`drivers.can.zenoh_bus`."""
    flags = ((1 if msg.is_extended_id else 0) | (2 if msg.is_remote_frame else 0)
             | (4 if msg.is_error_frame else 0) | (8 if msg.is_fd else 0))
    return (int(msg.arbitration_id), flags, float(msg.timestamp), int(msg.dlc),
            bytes(msg.data))


class FaultedCanLink(CanLink):
    """The simulator's CAN link with the bus faults of ``state``."""

    def attach(self, state: FaultState, step_ns: int) -> None:
        if self.side != "device":
            raise LinkError(f"link {self.name}: faults act on the simulator side only")
        if self._tx_nodes:
            raise LinkError(f"link {self.name}: attach faults before opening ports")
        self.faults = state
        self.fault_counts: dict[str, int] = dict.fromkeys(FAULT_COUNT_KEYS, 0)
        node_of = _cfp_src if self._version == 1 else None
        self._held = _HeldFrames(self.bus, BusFaults(state, self.name, step_ns, node_of))
        self._rx_line = DelayLine()

    def _device_tx_bus(self) -> Any:
        return self._held  # every device node sends through the faults

    def _sent(self, frames: int) -> None:
        pass  # counted when the frames really leave (flush)

    def _accept(self, msg: can.Message | None, now_ns: int) -> list[can.Message]:
        """Received frames (already counted) after the bus faults: what the devices get."""
        if msg is not None and not len(self._rx_line) and not self.faults.active(
                self.name, None, now_ns):
            return [msg]  # the usual frame: no fault on this bus, nothing held
        out = list(self._rx_line.due(now_ns))
        if msg is None:
            return out
        node = _cfp_src(msg) if self._version == 1 else None
        a = bus_action(self.faults, self.name, now_ns, bytes(msg.data), node=node)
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

    def _accept_raw(self, frames: list[RawFrame], now_ns: int) -> list[RawFrame]:
        if not len(self._rx_line) and not self.faults.active(self.name, None, now_ns):
            return frames  # the usual batch: no fault on this bus, nothing held
        out: list[RawFrame] = []
        for f in frames:
            out.extend(_raw_of(m) for m in self._accept(message_of(f, self.spec.channel), now_ns))
        return out

    def _idle(self, now_ns: int) -> None:
        if len(self._rx_line):
            self._feed(self._accept(None, now_ns), now_ns)

    def release_held(self, now_ns: int) -> None:
        if len(self._rx_line):
            self._feed(self._rx_line.due(now_ns), now_ns)

    def flush(self) -> None:
        held = self._held
        self.tx_count += held.release(self.now_ns)
        for k, v in held.faults.counts.items():
            self.fault_counts[k] = self.fault_counts.get(k, 0) - held.reported.get(k, 0) + v
        held.reported = dict(held.faults.counts)
        super().flush()


class FaultedZenohLink(ZenohLink):
    """The simulator's Zenoh link with the bus faults of ``state``."""

    def attach(self, state: FaultState, step_ns: int) -> None:
        if self.side != "device":
            raise LinkError(f"link {self.name}: faults act on the simulator side only")
        self.faults = state
        self.fault_step_ns = int(step_ns)
        self.fault_counts: dict[str, int] = dict.fromkeys(FAULT_COUNT_KEYS, 0)
        self._line = DelayLine()
        self._babbled_at: int | None = None

    def _verdict(self, a: BusAction, data: bytes, item: Any) -> bytes | None:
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

    def _transmit(self, pub: zenoh.Publisher, data: bytes, node: int | None) -> int:
        a = bus_action(self.faults, self.name, self.now_ns, data, node=node)
        passed = self._verdict(a, data, pub)
        if passed is None:
            return 0
        return super()._transmit(pub, passed, node)

    def _received(self, name: str, data: bytes) -> None:
        a = bus_action(self.faults, self.name, self.now_ns, data)
        passed = self._verdict(a, data, name)
        if passed is not None:
            self._deliver(name, passed)

    def flush(self) -> None:
        """Send the delayed messages now due and the babbling node's junk."""
        for item, data in self._line.due(self.now_ns):
            if isinstance(item, str):  # a delayed received message
                self._deliver(item, data)
            else:
                ZenohLink._transmit(self, item, data, None)  # no second verdict
        if self._babbled_at != self.now_ns and self._tx_pubs:
            self._babbled_at = self.now_ns
            pubs = list(self._tx_pubs.values())
            for i, (_, _, junk) in enumerate(babble_frames(self.faults, self.name, self.now_ns,
                                                           self.fault_step_ns)):
                ZenohLink._transmit(self, pubs[i % len(pubs)], junk, None)
                self.fault_counts["babbled"] += 1
        super().flush()  # this tick's messages, then the delayed and the junk, one sample

    def release_held(self, now_ns: int) -> None:
        if not len(self._line):
            return
        keep = []
        for item, data in self._line.due(now_ns):
            if isinstance(item, str):
                self._deliver(item, data)
            else:
                keep.append((item, data))  # a held outgoing message: sent by flush
        for item, data in keep:
            self._line.push(now_ns, (item, data))


class FaultedUartLink(UartLink):
    """The simulator's UART link with the line faults of ``state`` (byte errors)."""

    def attach(self, state: FaultState, step_ns: int) -> None:
        if self.side != "device":
            raise LinkError(f"link {self.name}: faults act on the simulator side only")
        self.faults = state
        self.fault_counts: dict[str, int] = dict.fromkeys(FAULT_COUNT_KEYS, 0)

    def _line(self, data: bytes) -> bytes:
        faulted = uart_bytes(self.faults, self.name, self._clock.t_ns, data)
        if faulted != data:
            self.fault_counts["uart_frames_hit"] += 1
        return faulted


def fault_backends(state: FaultState, step_ns: int) -> dict[str, LinkFactory]:
    """The simulator's link backends: each bus type's link with the faults of ``state``."""
    def make(cls: type[FaultedCanLink] | type[FaultedZenohLink] | type[FaultedUartLink]
             ) -> LinkFactory:
        def open_faulted(spec: BusSpec, side: Side, ctx: LinkContext) -> Link:
            link = cls.open(spec, side, ctx)
            try:
                link.attach(state, step_ns)
            except BaseException:
                link.close()
                raise
            return link
        return open_faulted

    return {"can": make(FaultedCanLink), "zenoh": make(FaultedZenohLink),
            "uart": make(FaultedUartLink)}
