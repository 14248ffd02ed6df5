"""CSP packets from recorded CAN traffic (any python-can log: ASC, BLF, candump, ...).

Frames are reassembled as a promiscuous node would (every destination), with
the log's timestamps as the time base for the reassembly timeout. Bad frames
are counted, never raised.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path

import can

from drivers.csp.cfp import DEFAULT_TIMEOUT_NS, Reassembler
from drivers.csp.header import CspPacket
from drivers.csp.node import check_crc
from drivers.errors import DecodeError, RejectCounters


def iter_packets(
    frames: Iterable[can.Message],
    version: int = 1,
    *,
    counters: RejectCounters | None = None,
    name: str = "canlog",
    timeout_ns: int = DEFAULT_TIMEOUT_NS,
) -> Iterator[tuple[int, CspPacket]]:
    """Yield ``(t_ns, packet)`` for every CSP packet completed by ``frames``.

    ``t_ns`` is the timestamp of the packet's last frame in integer nanoseconds
    (as the log gives it: seconds since the log or bus start).
    """
    rc = counters if counters is not None else RejectCounters()
    rx = Reassembler(version, rc, name, timeout_ns=timeout_ns)
    for m in frames:
        if m.is_error_frame or m.is_remote_frame:
            continue
        if not m.is_extended_id:
            rc.count(name, "address")
            continue
        t_ns = round(float(m.timestamp) * 1e9)
        rx.expire(t_ns)
        pkt = rx.feed(int(m.arbitration_id), bytes(m.data), t_ns)
        if pkt is None:
            continue
        try:
            yield t_ns, check_crc(pkt, required=False)
        except DecodeError as exc:
            rc.count(name, exc.reason)


def read_log(
    path: str | Path, version: int = 1, *, counters: RejectCounters | None = None
) -> Iterator[tuple[int, CspPacket]]:
    """:func:`iter_packets` over a log file python-can can read (by its suffix)."""
    with can.LogReader(str(path)) as reader:
        yield from iter_packets(reader, version, counters=counters)
