"""Links and device ports: how device payloads travel, whatever the bus.

A *link* is one bus of the harness (a CAN bus through python-can, a Zenoh
message link, a UART). A *device port* is one device's packet channel on
its link, seen from one side (``"fsw"``: the flight computer talking to the
device; ``"device"``: the emulated device talking to the flight computer).
Codecs produce and consume payload bytes; the port carries them:

* CAN: a CSP packet between the device's node address and the flight
  computer's (``drivers.csp``), fragmented into 29-bit CAN frames
  (:mod:`drivers.can.link`);
* Zenoh: the payload on ``vleo/link/<bus>/<device>/up`` (device to FSW) or
  ``.../down`` (FSW to device) (:mod:`drivers.zenoh_link`);
* UART: the device's framed byte stream on a pty, a serial port or Zenoh,
  paced at the baud rate on the simulator side (:mod:`drivers.uart.link`).

Every link counts what it has sent and received (``tx_count`` / ``rx_count``:
CAN frames, Zenoh messages, UART bytes); the lockstep barrier uses these
counts so that each side processes exactly the traffic of a tick, whatever the
transport's timing. :meth:`Link.advance` tells a link the simulation time
(pacing, log time stamps) before anything is sent for that time.

Backends are chosen by the harness's bus ``type`` through :data:`BACKENDS`, a
registry of ``"module:Class"`` names imported when first used (python-can's
interface registry is the model): this module imports none of them, and a new
transport is one :func:`register_backend` call. The links carry no fault
injection: the simulator opens its links with its own backends
(``open_links(..., backends=...)``), which wrap these with its fault hooks.
"""

from __future__ import annotations

import importlib
import threading
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Protocol, Self

from drivers.errors import RejectCounters
from vleo_hil.clock import StopRequested, WallTimer
from vleo_hil.harness import BusSpec, DeviceSpec, Harness
from vleo_hil.zenoh_session import ZenohSettings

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


@dataclass(frozen=True, slots=True)
class LinkContext:
    """What every backend may need to open a bus of the harness."""

    harness: Harness
    rejects: RejectCounters
    settings: ZenohSettings
    csp_version: int = 1
    #: write every CAN frame sent and received to ``<dir>/<bus>.asc``
    can_log_dir: Path | None = None

    @property
    def zenoh_endpoint(self) -> str:
        return (self.settings.connect or self.settings.listen)[0]


class Link:
    """Base of every link: counts, pumping, ports (see the module docstring)."""

    def __init__(self, spec: BusSpec, side: Side, rejects: RejectCounters) -> None:
        self.spec = spec
        self.name = spec.name
        self.side = side
        self.rejects = rejects
        self.tx_count = 0
        self.rx_count = 0
        self.now_ns = 0
        self.ports: dict[str, DevicePort] = {}
        #: set: the run is stopping; a link stops waiting for a slow reader (UART pty)
        self.stop_event: threading.Event | None = None

    @classmethod
    def open(cls, spec: BusSpec, side: Side, ctx: LinkContext) -> Self:
        """Open the bus ``spec`` for ``side`` (the registry's constructor)."""
        raise NotImplementedError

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
        """Deliver received frames held until ``now_ns`` (a link that holds frames: the
        simulator's faulted links; called once per tick, so they arrive even when no new
        frame comes)."""

    def close(self) -> None:
        pass


class LinkFactory(Protocol):
    """Opens one bus of the harness for one side."""

    def __call__(self, spec: BusSpec, side: Side, ctx: LinkContext) -> Link: ...


#: bus ``type`` of the harness -> ``"module:Class"`` of its backend (imported when used)
BACKENDS: dict[str, str] = {
    "can": "drivers.can.link:CanLink",
    "zenoh": "drivers.zenoh_link:ZenohLink",
    "uart": "drivers.uart.link:UartLink",
}


def register_backend(bus_type: str, target: str) -> None:
    """Make ``"module:Class"`` (a :class:`Link` subclass) the backend of ``bus_type``."""
    if ":" not in target:
        raise ValueError(f"backend {target!r}: expected 'module:Class'")
    BACKENDS[bus_type] = target


def backend(bus_type: str) -> type[Link]:
    """The :class:`Link` class registered for ``bus_type``."""
    target = BACKENDS.get(bus_type)
    if target is None:
        raise LinkError(f"bus type {bus_type!r} is not supported (have: "
                        f"{', '.join(sorted(BACKENDS))})")
    module, _, name = target.partition(":")
    cls = getattr(importlib.import_module(module), name, None)
    if not (isinstance(cls, type) and issubclass(cls, Link)):
        raise LinkError(f"backend {target!r} of bus type {bus_type!r} is not a Link class")
    return cls


def open_links(
    harness: Harness, side: Side, settings: ZenohSettings, rejects: RejectCounters,
    csp_version: int = 1, can_log_dir: Path | None = None,
    backends: Mapping[str, LinkFactory] | None = None,
) -> dict[str, Link]:
    """Open every bus of the harness that has a device on it, for one side.

    :param can_log_dir: if given, every CAN frame sent and received is written
        to ``<dir>/<bus>.asc`` with simulation-time stamps.
    :param backends: per bus type, a factory used instead of the registry's (the
        simulator's fault-injecting links).
    """
    ctx = LinkContext(harness, rejects, settings, csp_version, can_log_dir)
    links: dict[str, Link] = {}
    try:
        for name, spec in harness.buses.items():
            if not harness.devices_on(name):
                continue
            factory = (backends or {}).get(spec.type)
            links[name] = (factory(spec, side, ctx) if factory is not None
                           else backend(spec.type).open(spec, side, ctx))
    except BaseException:
        for opened in links.values():
            opened.close()
        raise
    return links
