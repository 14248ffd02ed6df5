"""UART links of the harness: one device per line, framed byte streams, byte-counted.

A UART bus carries one device (point to point). The link turns the device's
packets into the byte stream the real part would put on its line and back:

* ``twinkle``: SLIP frames (RFC 1055) around each request and reply;
* ``oem719``: OEM7 binary logs, self-delimiting (sync, length, CRC-32), split
  again by :class:`~drivers.codecs.oem719.Oem7Deframer`.

Transports (harness ``interface``):

* ``pty``: the simulator creates a pseudo-terminal and a symlink to its slave at
  the bus's device path (:func:`vleo_hil.harness.uart_device_path`); the FSW opens
  that path with pyserial, exactly as it would open ``/dev/ttyS1`` on the OBC;
* ``serial``: a real port (``device``), opened with pyserial on either side;
* ``zenoh``: the bytes on ``vleo/link/<bus>/uart/up`` (device to FSW) and
  ``.../down`` (FSW to device), for a simulator and an OBC on different hosts.

Pacing (simulator side only, device to FSW): bytes written at simulation time
``t`` leave at the baud rate (10 bits a byte) and are handed to the transport
only when their last bit is out (:meth:`UartLink.advance`). Bytes from the FSW
arrive unpaced. Lockstep counts *bytes*: ``tx_count`` is the bytes released to
the transport, ``rx_count`` the bytes read, so the FSW reads every byte the
simulator released for a tick before it runs that cycle.
"""

from __future__ import annotations

import contextlib
import os
import queue
import select
import termios
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Self

import zenoh

from drivers.codecs.oem719 import Oem7Deframer
from drivers.codecs.slip import SlipDeframer, slip_encode
from drivers.errors import RejectCounters
from drivers.links import DevicePort, Link, LinkContext, LinkError, Packet, Side
from drivers.uart.pacing import LinePacer
from drivers.uart.pty_link import PtyLink
from vleo_hil.clock import WallTimer
from vleo_hil.harness import BusSpec, DeviceSpec, uart_device_path
from vleo_hil.zenoh_session import ZenohSettings, shared_session

#: The port number packets from a UART carry (a UART has no ports).
UART_PORT = 0
OPEN_TIMEOUT_S = 30.0


class _Framing:
    """How one device kind's packets become bytes on a line and back."""

    def __init__(self, kind: str, name: str, rejects: RejectCounters) -> None:
        self._rx: SlipDeframer | Oem7Deframer
        if kind == "twinkle":
            self.frame: Callable[[bytes], bytes] = slip_encode
            self._rx = SlipDeframer(max_len=256, counters=rejects, name=f"{name}.slip")
        elif kind == "oem719":
            self.frame = bytes
            self._rx = Oem7Deframer(rejects, name=f"{name}.oem7")
        else:
            raise LinkError(f"device {name}: no UART framing for kind {kind!r} "
                            "(twinkle: SLIP, oem719: OEM7)")

    def deframe(self, data: bytes) -> list[bytes]:
        return self._rx.feed(data)


class _Clock:
    """Simulation time holder for :class:`PtyLink` (set by :meth:`UartLink.advance`)."""

    def __init__(self) -> None:
        self.t_ns = 0

    def now_ns(self) -> int:
        return self.t_ns


class UartLink(Link):
    """One UART bus of the harness, from one side (see module docstring)."""

    def __init__(self, spec: BusSpec, side: Side, rejects: RejectCounters,
                 zenoh_endpoint: str, settings: ZenohSettings | None = None,
                 open_timeout_s: float = OPEN_TIMEOUT_S) -> None:
        super().__init__(spec, side, rejects)
        self.path = uart_device_path(spec, zenoh_endpoint)
        self._clock = _Clock()
        self._pty: PtyLink | None = None
        self._serial: object | None = None
        self._pacer: LinePacer | None = None
        self._zq: queue.SimpleQueue[bytes] = queue.SimpleQueue()
        self._zsub: zenoh.Subscriber | None = None
        self._zpub: zenoh.Publisher | None = None
        self._symlink: Path | None = None
        self._created: list[Path] = []
        self._framing: _Framing | None = None
        self._port: DevicePort | None = None
        self.paced = side == "device"
        self.hung_up = False
        iface = spec.interface
        if iface == "pty" and side == "device":
            self._pty = PtyLink(spec.baud, self._clock)
            self._make_symlink(self._pty.slave_path)
        elif iface in ("pty", "serial"):
            self._serial = self._open_serial(open_timeout_s)
            if side == "device":
                self._pacer = LinePacer(spec.baud)
        elif iface == "zenoh":
            if settings is None:
                raise LinkError(f"bus {spec.name}: a Zenoh UART needs Zenoh settings")
            session = shared_session(settings)
            up, down = f"vleo/link/{spec.name}/uart/up", f"vleo/link/{spec.name}/uart/down"
            rx_key, tx_key = (up, down) if side == "fsw" else (down, up)
            self._zpub = session.declare_publisher(
                tx_key, reliability=zenoh.Reliability.RELIABLE,
                congestion_control=zenoh.CongestionControl.BLOCK)
            self._zsub = session.declare_subscriber(
                rx_key, lambda s: self._zq.put(bytes(s.payload)))
            if side == "device":
                self._pacer = LinePacer(spec.baud)
        else:
            raise LinkError(f"bus {spec.name}: unsupported UART interface {iface!r}")

    @classmethod
    def open(cls, spec: BusSpec, side: Side, ctx: LinkContext) -> Self:
        return cls(spec, side, ctx.rejects, ctx.zenoh_endpoint, ctx.settings)

    # ------------------------------------------------------------------ opening
    def _make_symlink(self, target: str) -> None:
        from drivers.uart.pty_link import LinkPathError, place_symlink

        link = Path(self.path)
        try:
            self._created = place_symlink(link, target,
                                          private_parent=not self.spec.device_path)
        except LinkPathError as exc:
            raise LinkError(f"bus {self.name}: cannot link the pty {target}: {exc}") from None
        self._symlink = link

    def _open_serial(self, timeout_s: float) -> object:
        import serial

        from drivers.uart.pty_link import LinkPathError, check_pty_link

        timer = WallTimer()
        pause = threading.Event()
        emulated = self.spec.interface == "pty" and not self.spec.device_path
        while True:
            try:
                if emulated and not check_pty_link(Path(self.path)):
                    raise OSError(f"{self.path} does not exist yet")
                return serial.Serial(self.path, self.spec.baud, timeout=0, write_timeout=5.0,
                                     exclusive=False)
            except LinkPathError as exc:
                raise LinkError(f"bus {self.name}: {exc}") from None
            except (serial.SerialException, OSError) as exc:
                if timer.elapsed_s() >= timeout_s:
                    raise LinkError(f"bus {self.name}: cannot open {self.path} "
                                    f"after {timeout_s:.0f} s: {exc}") from None
            pause.wait(0.05)  # the simulator has not created the pty yet

    # ------------------------------------------------------------------ ports
    def port(self, device: DeviceSpec) -> DevicePort:
        if self._port is not None:
            raise LinkError(f"UART {self.name} already carries {self._port.device.name}; "
                            f"cannot add {device.name}")
        self._framing = framing = _Framing(device.kind, device.name, self.rejects)

        def send(payload: bytes, port: int) -> int:
            self._write(self._line(framing.frame(payload)))
            return 1

        self._port = DevicePort(device, self.side, send)
        self.ports[device.name] = self._port
        return self._port

    def _line(self, data: bytes) -> bytes:
        """The bytes one framed packet puts on the line (a seam: the simulator's faulted
        link changes them)."""
        return data

    def _write(self, data: bytes) -> None:
        if self._pty is not None:
            self._pty.write(data)  # paced; released by advance()
        elif self._pacer is not None:
            self._pacer.write(data, self._clock.t_ns)
        else:
            self._transmit(data)

    def _transmit(self, data: bytes) -> None:
        """Put bytes on the transport now and count them."""
        if not data:
            return
        if self._zpub is not None:
            self._zpub.put(data)
        elif self._serial is not None:
            import serial

            if self.hung_up:
                return  # nobody at the other end: the bytes are lost, as on a real line
            try:
                n = self._serial.write(data)  # type: ignore[attr-defined]
                self._serial.flush()  # type: ignore[attr-defined]
            except (serial.SerialException, OSError, termios.error):
                # the other end went away (flush is tcdrain, which raises termios.error
                # with EIO on a pty whose master is closed): the bytes are lost
                self.hung_up = True
                return
            if n != len(data):
                raise LinkError(f"UART {self.name}: wrote {n} of {len(data)} bytes")
        self.tx_count += len(data)

    # ------------------------------------------------------------------ time
    def advance(self, now_ns: int, flush: bool = False) -> int:
        """Simulator side: move the line to ``now_ns`` and hand out the bytes now sent.

        ``flush`` sends everything queued (the run's last tick). Returns the bytes
        released; they are in the transport (counted in ``tx_count``) on return.
        """
        self._clock.t_ns = now_ns
        if self._pty is not None:
            n = self._pty.release_all() if flush else self._pty.pump()
            timer = WallTimer()
            while not self._pty.drain(0.25):  # in slices: a stop request ends the wait
                if self.stop_event is not None and self.stop_event.is_set():
                    break
                if timer.elapsed_s() >= 10.0:
                    raise LinkError(f"UART {self.name}: the FSW does not read {self.path} "
                                    f"({self._pty.backlog} bytes pending)")
            self.tx_count += n
            return n
        if self._pacer is not None:
            data = self._pacer.flush() if flush else self._pacer.release(now_ns)
            self._transmit(data)
            return len(data)
        return 0

    # ------------------------------------------------------------------ receiving
    def _read_available(self, timeout_s: float) -> bytes:
        if self._pty is not None:
            data = self._pty.read()
            if not data and timeout_s > 0:
                select.select([self._pty._master], [], [], timeout_s)
                data = self._pty.read()
            return data
        if self._serial is not None:
            import serial

            ser = self._serial
            if self.hung_up:
                return b""
            try:
                data = ser.read(65536)  # type: ignore[attr-defined]
                if not data and timeout_s > 0:
                    select.select([ser.fileno()], [], [], timeout_s)  # type: ignore[attr-defined]
                    data = ser.read(65536)  # type: ignore[attr-defined]
            except (serial.SerialException, OSError, termios.error):
                # the other end went away (the simulator closed its pty at the end of
                # a run, or a USB adapter was pulled): no more bytes, say so once
                self.hung_up = True
                return b""
            return bytes(data)
        chunks = []
        try:
            chunks.append(self._zq.get(timeout=timeout_s) if timeout_s > 0
                          else self._zq.get_nowait())
            while True:
                chunks.append(self._zq.get_nowait())
        except queue.Empty:
            pass
        return b"".join(chunks)

    def pump(self, now_ns: int, timeout_s: float = 0.0) -> int:
        data = self._read_available(timeout_s)
        if not data:
            return 0
        self.rx_count += len(data)
        if self._port is None or self._framing is None:
            self.rejects.count(f"{self.name}.uart", "address")
            return len(data)
        for frame in self._framing.deframe(data):
            self._port.inbox.append(Packet(frame, UART_PORT, self._port.device.name))
        return len(data)

    def inject(self, data: bytes) -> None:
        """Test hook: put raw bytes on the line unpaced and uncounted (line noise)."""
        if self._pty is not None:
            os.write(self._pty._master, data)
        elif self._serial is not None:
            self._serial.write(data)  # type: ignore[attr-defined]
        elif self._zpub is not None:
            self._zpub.put(data)

    def close(self, linger_s: float = 2.0) -> None:
        """Close the link; a simulator pty first waits (up to ``linger_s``) until the FSW has
        read what is in it, since closing a pty master discards the slave's unread bytes."""
        if self._pty is not None:
            # Bytes written to the master reach the slave's queue asynchronously (the
            # kernel's flip buffer), so an empty queue right after a write proves
            # nothing: wait a moment, then for the queue to be seen empty twice.
            timer = WallTimer()
            pause = threading.Event()
            if self._pty.bytes_tx:
                pause.wait(0.05)
                empty = 0
                while empty < 2 and timer.elapsed_s() < linger_s:
                    empty = empty + 1 if self._pty.unread() == 0 else 0
                    pause.wait(0.02)
            self._pty.close()
        if self._serial is not None:
            # the other end may be gone: nothing left to close cleanly then
            with contextlib.suppress(OSError, termios.error):
                self._serial.close()  # type: ignore[attr-defined]
        if self._zsub is not None:
            self._zsub.undeclare()
        if self._zpub is not None:
            self._zpub.undeclare()
        if self._symlink is not None and self._pty is not None:
            from drivers.uart.pty_link import remove_symlink

            remove_symlink(self._symlink, self._pty.slave_path, self._created)
