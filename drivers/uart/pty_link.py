"""Emulated UART on a pseudo-terminal pair, paced at the configured baud rate.

The emulator holds the master side; the flight software opens the slave path
with pyserial exactly as it would open ``/dev/ttyS1`` on the OBC::

    link = PtyLink(baud=115200, clock=clock)
    port = serial.Serial(link.slave_path, 115200, timeout=0)   # FSW side

Bytes the emulator :meth:`PtyLink.write`\\ s are queued and released to the pty
only when the simulated line would have finished sending them: a byte takes
``bits_per_byte / baud`` seconds (10 bits: start, 8 data, stop), back to back,
starting when the line is free. Time comes from ``clock.now_ns()`` (the
simulation clock, lockstep or real time), so runs stay deterministic; call
:meth:`PtyLink.pump` whenever the clock advances (:meth:`PtyLink.next_due_ns`
tells when the next byte is due). The slave is put in raw mode at creation, so
bytes written before the FSW opens it are neither echoed nor translated.
Bytes from the FSW (commands) are read unpaced with :meth:`PtyLink.read`.
"""

from __future__ import annotations

import contextlib
import errno
import os
import stat
import tty
from collections import deque
from pathlib import Path
from typing import Protocol


class LinkPathError(OSError):
    """A path for the pty symlink that is not safe to use (another user's, not private,
    or already there): the run stops instead of using it."""


def check_private_dir(d: Path) -> None:
    """``d`` is a real directory (no symlink), ours, and closed to group and others."""
    try:
        st = d.lstat()
    except OSError as exc:
        raise LinkPathError(f"{d}: {exc.strerror or exc}") from None
    if not stat.S_ISDIR(st.st_mode):
        raise LinkPathError(f"{d}: not a directory (a symlink or a file is never followed)")
    if st.st_uid != os.getuid():
        raise LinkPathError(f"{d}: owned by uid {st.st_uid}, not by us: refusing to use it")
    if st.st_mode & 0o077:
        raise LinkPathError(f"{d}: open to group/others (mode {stat.S_IMODE(st.st_mode):o}): "
                            "refusing to use it")


def private_dir(d: Path) -> Path:
    """Create ``d`` (mode 0700) or check that the existing one is ours and private."""
    try:
        d.mkdir(mode=0o700)
    except FileExistsError:
        pass
    except OSError as exc:
        raise LinkPathError(f"{d}: cannot create: {exc.strerror or exc}") from None
    check_private_dir(d)
    return d


def _is_our_stale_link(p: Path) -> bool:
    """A symlink of ours to a pty that no longer exists (left by a killed run)."""
    try:
        st = p.lstat()
    except OSError:
        return False
    return (stat.S_ISLNK(st.st_mode) and st.st_uid == os.getuid()
            and os.readlink(p).startswith("/dev/pts/") and not p.exists())


def place_symlink(link: Path, target: str, *, private_parent: bool) -> list[Path]:
    """Make ``link`` point to the pty ``target``; return the directories created.

    ``private_parent``: the parent is the run's own directory (created 0700 or checked
    ours and private). Otherwise (a harness ``device`` path) missing parents are
    created and remembered so that only they are removed at the end. Nothing that is
    already at ``link`` is replaced, except a dangling symlink of ours to a pty."""
    created: list[Path] = []
    if private_parent:  # per-user, kept (another run of ours may be using it)
        private_dir(link.parent)
    else:
        missing = [q for q in [link.parent, *link.parent.parents] if not q.exists()]
        for q in reversed(missing):
            try:
                q.mkdir(mode=0o700)
            except OSError as exc:
                raise LinkPathError(f"{q}: cannot create: {exc.strerror or exc}") from None
            created.append(q)
    if _is_our_stale_link(link):
        link.unlink()
    try:
        os.symlink(target, link)
    except FileExistsError:
        raise LinkPathError(f"{link}: already exists and is not ours to replace") from None
    except OSError as exc:
        raise LinkPathError(f"{link}: {exc.strerror or exc}") from None
    return created


def check_pty_link(link: Path) -> bool:
    """FSW side, before opening an emulated pty by its per-run path: False while the
    simulator has not made it yet; LinkPathError if the directory is not ours and
    private or the link is not ours (someone else would be feeding the FSW)."""
    if not link.parent.exists():
        return False
    check_private_dir(link.parent)
    try:
        st = link.lstat()
    except FileNotFoundError:
        return False
    if not stat.S_ISLNK(st.st_mode) or st.st_uid != os.getuid():
        raise LinkPathError(f"{link}: not a symlink of ours to a pty: refusing to open it")
    return True


def remove_symlink(link: Path, target: str, created: list[Path]) -> None:
    """Undo :func:`place_symlink`: the link if it still is ours to ``target``, then the
    directories the run created, deepest first, if empty. Nothing else is touched."""
    try:
        st = link.lstat()
        if stat.S_ISLNK(st.st_mode) and st.st_uid == os.getuid() and os.readlink(link) == target:
            link.unlink()
    except OSError:
        pass
    for d in sorted(created, key=lambda q: len(q.parts), reverse=True):
        with contextlib.suppress(OSError):
            d.rmdir()  # only when empty


class Clock(Protocol):
    """Anything with ``now_ns()``: simulation time in integer nanoseconds."""

    def now_ns(self) -> int: ...


class PtyLink:
    """Emulator end of a paced pty serial link.

    :param baud: line rate [bit/s].
    :param clock: source of simulation time (``now_ns()`` [ns]).
    :param bits_per_byte: bits on the line per byte (10 for 8N1).
    :param max_queue: bytes that may wait for the line before :meth:`write` refuses, and
        bytes kept for a slave nobody reads before the oldest are dropped
        (counted in ``overrun_bytes``) [bytes].
    """

    def __init__(
        self, baud: int, clock: Clock, *, bits_per_byte: int = 10, max_queue: int = 1 << 20
    ) -> None:
        if isinstance(baud, bool) or not isinstance(baud, int) or baud <= 0:
            raise ValueError(f"PtyLink: baud must be a positive integer, got {baud!r}")
        if bits_per_byte <= 0 or max_queue <= 0:
            raise ValueError("PtyLink: bits_per_byte and max_queue must be positive")
        self.baud = baud
        self.clock = clock
        self.bits_per_byte = bits_per_byte
        self.max_queue = max_queue
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.slave_path = os.ttyname(self._slave)
        # queued chunks: (line start time of the chunk [ns], data, bytes already released)
        self._queue: deque[tuple[int, bytes, int]] = deque()
        self._queued = 0
        self._line_free_ns = 0
        self._out = bytearray()  # released but not yet accepted by the pty
        self.bytes_tx = 0
        self.bytes_rx = 0
        self.overrun_bytes = 0
        self._closed = False

    def _done_ns(self, start_ns: int, k: int) -> int:
        """Time at which the k-th byte (1-based) of a chunk started at ``start_ns`` is sent."""
        num = k * self.bits_per_byte * 1_000_000_000
        return start_ns + -(-num // self.baud)  # ceil

    def write(self, data: bytes) -> int:
        """Queue bytes for the line at the current simulation time; return the count."""
        if self._closed:
            raise ValueError("PtyLink: write on a closed link")
        data = bytes(data)
        if not data:
            return 0
        if self._queued + len(data) > self.max_queue:
            raise BufferError(
                f"PtyLink: {self._queued + len(data)} bytes would wait for the line "
                f"(max_queue {self.max_queue})"
            )
        start = max(self.clock.now_ns(), self._line_free_ns)
        self._queue.append((start, data, 0))
        self._queued += len(data)
        self._line_free_ns = self._done_ns(start, len(data))
        return len(data)

    def next_due_ns(self) -> int | None:
        """Simulation time at which the next queued byte finishes on the line."""
        if not self._queue:
            return None
        start, _, sent = self._queue[0]
        return self._done_ns(start, sent + 1)

    @property
    def line_free_ns(self) -> int:
        """Simulation time at which everything queued so far has been sent."""
        return self._line_free_ns

    def pump(self) -> int:
        """Release to the pty every byte whose line time has passed; return how many."""
        now = self.clock.now_ns()
        released = 0
        while self._queue:
            start, data, sent = self._queue[0]
            # number of bytes of this chunk done by `now`: k with done_ns(start, k) <= now
            if now < start:
                break
            k = min(len(data), (now - start) * self.baud // (self.bits_per_byte * 1_000_000_000))
            if k <= sent:
                break
            self._out += data[sent:k]
            released += k - sent
            if k == len(data):
                self._queue.popleft()
            else:
                self._queue[0] = (start, data, k)
                break
        self._queued -= released
        self._flush()
        return released

    def _flush(self) -> None:
        excess = len(self._out) - self.max_queue
        if excess > 0:  # nobody reads the slave: the oldest bytes are lost, as on a real UART
            del self._out[:excess]
            self.overrun_bytes += excess
        while self._out:
            try:
                n = os.write(self._master, self._out)
            except BlockingIOError:
                return  # pty buffer full: the reader is behind; retry on the next pump
            self.bytes_tx += n
            del self._out[:n]

    def drain(self, timeout_s: float) -> bool:
        """Wait (up to ``timeout_s`` of wall time) until the pty took every released byte.

        Lockstep announces released bytes as sent, so they must be in the pty
        before the tick goes out. Returns False if the reader is too far behind.
        """
        import select

        from vleo_hil.clock import WallTimer

        timer = WallTimer()
        while self._out:
            left = timeout_s - timer.elapsed_s()
            if left <= 0:
                return False
            select.select([], [self._master], [], min(left, 0.05))
            self._flush()
        return True

    def release_all(self) -> int:
        """Release every queued byte now (end of a run); return how many."""
        n = self._queued
        for _, data, sent in self._queue:
            self._out += data[sent:]
        self._queue.clear()
        self._queued = 0
        self._flush()
        return n

    @property
    def backlog(self) -> int:
        """Bytes released by the pacing but not yet taken by the pty."""
        return len(self._out)

    def read(self, n: int = 4096) -> bytes:
        """Bytes the FSW has written to the slave (non-blocking; b"" if none)."""
        try:
            data = os.read(self._master, n)
        except BlockingIOError:
            return b""
        except OSError as exc:
            if exc.errno == errno.EIO:  # no slave open right now
                return b""
            raise
        self.bytes_rx += len(data)
        return data

    def unread(self) -> int:
        """Bytes in the pty that the slave's reader has not taken yet."""
        import fcntl
        import struct
        import termios

        if self._closed:
            return 0
        buf = fcntl.ioctl(self._slave, termios.FIONREAD, b"\0\0\0\0")
        return int(struct.unpack("i", buf)[0]) + len(self._out)

    def close(self) -> None:
        """Close both ends of the pty."""
        if not self._closed:
            self._closed = True
            os.close(self._master)
            os.close(self._slave)

    def __enter__(self) -> PtyLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
