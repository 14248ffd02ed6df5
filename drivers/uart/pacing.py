"""Baud-rate pacing of a byte stream against simulation time (no I/O).

:class:`LinePacer` is the line model :class:`~drivers.uart.pty_link.PtyLink`
applies to its pty, for the other byte sinks (a Zenoh key, a real serial port):
bytes written at simulation time ``t`` start on the line when it is free, each
takes ``bits_per_byte / baud`` seconds, and :meth:`LinePacer.release` hands out
exactly the bytes whose last bit has left the line by the given time. The
released count is a function of simulation time only, which is what keeps the
lockstep barrier deterministic (docs/devices.md, "lockstep accounting").
"""

from __future__ import annotations

from collections import deque

NS_PER_S = 1_000_000_000


class LinePacer:
    """Queue of bytes waiting for a serial line of ``baud`` bit/s.

    :param baud: line rate [bit/s].
    :param bits_per_byte: bits per byte on the line (10 for 8N1).
    :param max_queue: most bytes allowed to wait [bytes]; beyond it :meth:`write`
        raises ``BufferError`` (a device writing faster than its line).
    """

    def __init__(self, baud: int, bits_per_byte: int = 10, max_queue: int = 1 << 20) -> None:
        if isinstance(baud, bool) or not isinstance(baud, int) or baud <= 0:
            raise ValueError(f"LinePacer: baud must be a positive integer, got {baud!r}")
        if bits_per_byte <= 0 or max_queue <= 0:
            raise ValueError("LinePacer: bits_per_byte and max_queue must be positive")
        self.baud = baud
        self.bits_per_byte = bits_per_byte
        self.max_queue = max_queue
        self._queue: deque[tuple[int, bytes, int]] = deque()  # (start ns, data, released)
        self._queued = 0
        self._line_free_ns = 0
        self.bytes_released = 0

    def byte_time_ns(self, k: int) -> int:
        """Line time of ``k`` bytes [ns], rounded up."""
        return -(-k * self.bits_per_byte * NS_PER_S // self.baud)

    def write(self, data: bytes, now_ns: int) -> int:
        """Queue ``data`` at simulation time ``now_ns`` [ns]; return its length."""
        data = bytes(data)
        if not data:
            return 0
        if self._queued + len(data) > self.max_queue:
            raise BufferError(f"LinePacer: {self._queued + len(data)} bytes would wait for "
                              f"the line (max_queue {self.max_queue})")
        start = max(now_ns, self._line_free_ns)
        self._queue.append((start, data, 0))
        self._queued += len(data)
        self._line_free_ns = start + self.byte_time_ns(len(data))
        return len(data)

    @property
    def queued(self) -> int:
        """Bytes written but not yet released."""
        return self._queued

    @property
    def line_free_ns(self) -> int:
        """Simulation time at which everything queued so far has left the line [ns]."""
        return self._line_free_ns

    def release(self, now_ns: int) -> bytes:
        """Every byte whose line time has ended by ``now_ns``, in order."""
        out = bytearray()
        per_byte = self.bits_per_byte * NS_PER_S
        while self._queue:
            start, data, sent = self._queue[0]
            if now_ns < start:
                break
            k = min(len(data), (now_ns - start) * self.baud // per_byte)
            if k <= sent:
                break
            out += data[sent:k]
            if k == len(data):
                self._queue.popleft()
            else:
                self._queue[0] = (start, data, k)
                break
        self._queued -= len(out)
        self.bytes_released += len(out)
        return bytes(out)

    def flush(self) -> bytes:
        """Everything queued, now (end of a run: nothing is left on the line)."""
        out = b"".join(d[s:] for _, d, s in self._queue)
        self._queue.clear()
        self._queued = 0
        self.bytes_released += len(out)
        return out
