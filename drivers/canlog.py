"""CAN logs of a run: recording with simulation-time stamps, and decoding to device messages.

:class:`CanRecorder` wraps a python-can bus: every frame sent through it and
every frame received from it is written, as it passes, to a python-can log
writer (ASC by default, BLF or candump ``.log`` by the file's suffix) with the
*simulation* time of the link as its time stamp (seconds since the run epoch),
so a log lines up with the truth and the FSW records, whatever the wall clock
did. The file is flushed once per second of simulation time, so a killed
process loses at most its last second of log. The recorder is itself used
where a bus is (``send``, ``recv``, ``shutdown``; anything else is forwarded).

:func:`decode_log` turns such a log (or any log python-can reads) back into
device messages using the harness's node addresses, through
:mod:`drivers.csp.canlog` (reassembly) and :mod:`drivers.codecs.devices`
(rparam dispatch). ``vleo-hil canlog decode FILE`` prints them.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import can

from drivers.codecs.devices import DEVICES, decode_log_packets
from drivers.csp.canlog import read_log
from drivers.errors import RejectCounters
from vleo_hil.harness import Harness

NS_PER_S = 1_000_000_000


class CanRecorder:
    """A bus whose traffic is logged with simulation-time stamps.

    :param bus: the python-can bus to wrap.
    :param path: log file (suffix chooses the format: ``.asc``, ``.blf``, ``.log``).
    :param now_ns: simulation time of the link [ns since the run epoch].
    """

    def __init__(self, bus: can.BusABC, path: Path, now_ns: Callable[[], int],
                 epoch_utc: datetime | None = None) -> None:
        self._bus = bus
        self._now_ns = now_ns
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # ASC: stamps = run epoch (Unix s) + sim time, so that the header dates are the run
        # epoch while the file's times (relative to the first event) stay sim seconds;
        # BLF and candump logs hold absolute stamps: sim seconds there
        asc = self.path.suffix.lower() == ".asc"
        self._epoch_s = (epoch_utc.astimezone(UTC).timestamp()
                         if asc and epoch_utc is not None else 0.0)
        self._writer: Any = (_RunEpochASCWriter(str(self.path), self._epoch_s) if asc
                             else can.Logger(str(self.path)))
        self.frames = 0
        self._next_flush_ns = NS_PER_S
        if isinstance(self._writer, can.ASCWriter):
            # ASC times are relative to the first event: anchor them at t = 0 (the epoch),
            # so the file's times are simulation seconds
            self._writer.log_event("vleo-hil: time stamps are simulation seconds since "
                                   "the run epoch (header dates, UTC)", self._epoch_s)

    def _log(self, msg: can.Message, rx: bool) -> None:
        rec = can.Message(
            timestamp=self._epoch_s + self._now_ns() / NS_PER_S,
            arbitration_id=msg.arbitration_id,
            is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
            is_error_frame=msg.is_error_frame, dlc=msg.dlc, data=bytes(msg.data),
            is_rx=rx, channel=0)
        self._writer.on_message_received(rec)
        self.frames += 1
        t_ns = self._now_ns()
        if t_ns >= self._next_flush_ns:
            self._next_flush_ns = (t_ns // NS_PER_S + 1) * NS_PER_S
            f = getattr(self._writer, "file", None)
            if f is not None:
                f.flush()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._bus.send(msg, timeout)
        self._log(msg, rx=False)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        msg = self._bus.recv(timeout=timeout)
        if msg is not None:
            self._log(msg, rx=True)
        return msg

    def shutdown(self) -> None:
        try:
            self._writer.stop()
        finally:
            self._bus.shutdown()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._bus, name)


class _RunEpochASCWriter(can.ASCWriter):
    """ASC writer whose header dates (``date``, ``Begin Triggerblock``) are the run epoch
    in UTC, not the host's clock or 1970."""

    def __init__(self, file: str, epoch_s: float) -> None:
        self._epoch_dt = datetime.fromtimestamp(epoch_s, UTC)
        super().__init__(file)

    def _format_header_datetime(self, dt: datetime) -> str:
        return super()._format_header_datetime(self._epoch_dt)


@dataclass(frozen=True, slots=True)
class LogEntry:
    """One device message recovered from a CAN log."""

    t_ns: int
    src: int
    dst: int
    device: str
    kind: str
    entry: str  # "command", "telemetry" or "request"
    message: dict[str, Any]

    def as_json(self) -> str:
        return json.dumps({"t_s": self.t_ns / NS_PER_S, "src": self.src, "dst": self.dst,
                           "device": self.device, "kind": self.kind, "entry": self.entry,
                           "message": self.message}, separators=(",", ":"))

    def as_row(self) -> str:
        body = ", ".join(f"{k}={_fmt(v)}" for k, v in self.message.items()
                         if k not in ("type", "t_ns"))
        return (f"{self.t_ns / NS_PER_S:12.6f}  {self.src:2d} -> {self.dst:2d}  "
                f"{self.device:<14s} {self.entry:<9s} {self.message.get('type', '')}: {body}")


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


def harness_nodes(harness: Harness, bus: str | None = None) -> dict[int, tuple[str, str, int]]:
    """CSP address -> (device name, kind, instance) of the CAN devices of the harness."""
    out: dict[int, tuple[str, str, int]] = {}
    seen: dict[str, int] = {}
    for d in harness.devices.values():
        seen[d.kind] = seen.get(d.kind, 0) + 1
        if harness.buses[d.bus].type != "can" or d.address is None:
            continue
        if bus is not None and d.bus != bus:
            continue
        out[d.address] = (d.name, d.kind, seen[d.kind])
    return out


def decode_log(path: str | Path, harness: Harness, *, bus: str | None = None,
               csp_version: int = 1,
               counters: RejectCounters | None = None) -> Iterator[LogEntry]:
    """Device messages of a CAN log, in log order (bad packets counted in ``counters``)."""
    rc = counters if counters is not None else RejectCounters()
    nodes = harness_nodes(harness, bus)
    names = {addr: name for addr, (name, _, _) in nodes.items()}
    by_kind = {addr: (kind, inst) for addr, (_, kind, inst) in nodes.items() if kind in DEVICES}
    packets = read_log(path, csp_version, counters=rc)
    for t_ns, src, dst, dec in decode_log_packets(packets, by_kind, rc):
        addr = dst if dst in by_kind else src
        msg: dict[str, Any] = (dec.message.to_dict() if dec.message is not None
                               else {"rows": list(dec.names)})
        if dec.seq is not None:
            msg["seq"] = dec.seq
        yield LogEntry(t_ns, src, dst, names[addr], dec.device, dec.kind, msg)
