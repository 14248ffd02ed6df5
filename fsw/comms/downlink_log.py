"""The FSW's downlink log: what became of every telemetry frame the link made.

:class:`DownlinkLog` is written by :class:`fsw.comms.link.SpacecraftLink` when
``LinkConfig.sent_log`` is set (the FSW puts it in its store directory as
``downlink.jsonl``). It is append-only JSON lines, one object per line, with an
``ev`` field:

``boot``
    ``{"ev":"boot","format":1,"sysid":1,"compid":1,"t_ns":T}``: a link was opened
    (a restarted FSW appends a new boot; frame numbers ``n`` restart at 0).
``tx``
    ``{"ev":"tx","n":N,"seq":S,"msgid":M,"crc":C,"t_ns":T}``: frame number ``N``
    (0, 1, ... per boot; the 32-bit VLEO_LINK ``tx_count`` counts the same) was
    made with MAVLink sequence number ``S`` (8 bit), message id ``M`` and frame
    checksum ``C`` (the 16-bit MAVLink CRC of the packed frame) at flight time ``T``
    and handed to the link at once.
``store``
    Same fields: the frame was made during loss of signal (or behind a backlog)
    and put in the store-and-forward buffer.
``backlog``
    ``{"ev":"backlog","n":N,"t_ns":T}``: stored frame ``N`` left the store at ``T``.
``overflow`` / ``lost_emulated`` / ``send_error`` / ``unsent``
    ``{"ev":...,"n":N,"t_ns":T}``: frame ``N`` was dropped at the store because it
    was full (the oldest goes), dropped by the link emulation's loss model, refused
    by the socket (nobody listening, buffer full), or was still on board (store or
    latency line) when the link closed.

``end``
    ``{"ev":"end","n":N,"t_ns":T}``: the link closed cleanly after making ``N``
    frames in this boot. A boot without it was cut (a SIGKILL, a crash): up to its
    last buffered second is missing, and the reconciliation reports that as a loss
    (``log_cut``), never as NOTHING LOST.

A frame's fate is its last event. Lines are buffered and written (and flushed)
once per second of flight time and at close, so the cost is one ``write`` per
second; :func:`read_downlink_log` reads a file back (a torn last line of a
killed FSW is ignored and counted).
"""

from __future__ import annotations

import json
from array import array
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

NS_PER_S = 1_000_000_000
FORMAT = 1
DROP_EVENTS = ("overflow", "lost_emulated", "send_error", "unsent")


def frame_fields(frame: bytes) -> tuple[int, int, int]:
    """(seq, msgid, crc) of a packed MAVLink 2 (or 1) frame."""
    if len(frame) >= 12 and frame[0] == 0xFD:
        n = frame[1]
        msgid = frame[7] | (frame[8] << 8) | (frame[9] << 16)
        crc = frame[10 + n] | (frame[11 + n] << 8)
        return frame[4], msgid, crc
    if len(frame) >= 8 and frame[0] == 0xFE:
        n = frame[1]
        return frame[2], frame[5], frame[6 + n] | (frame[7 + n] << 8)
    raise ValueError(f"not a MAVLink frame: {frame[:12].hex()}")


class DownlinkLog:
    """Append-only writer of the downlink log (see the module docstring).

    :param path: the ``.jsonl`` file (parent directories are created; an existing
        file is appended to).
    :param sysid: MAVLink system id of the link.
    :param compid: MAVLink component id of the link.
    :param t_ns: flight time of the boot [ns].
    """

    def __init__(self, path: Path, sysid: int, compid: int, t_ns: int = 0) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f: IO[str] | None = self.path.open("a", encoding="ascii")
        self._buf: list[str] = []
        self._next_flush_ns = (t_ns // NS_PER_S + 1) * NS_PER_S
        self.lines = 0
        self._made = 0
        self._t_ns = t_ns
        self._buf.append(f'{{"ev":"boot","format":{FORMAT},"sysid":{sysid},'
                         f'"compid":{compid},"t_ns":{t_ns}}}\n')
        self.flush()

    def made(self, n: int, frame: bytes, t_ns: int, stored: bool) -> None:
        """Frame ``n`` was made at ``t_ns``: handed to the link, or stored."""
        seq, msgid, crc = frame_fields(frame)
        self._made += 1
        self._t_ns = max(self._t_ns, t_ns)
        ev = "store" if stored else "tx"
        self._buf.append(f'{{"ev":"{ev}","n":{n},"seq":{seq},"msgid":{msgid},"crc":{crc},'
                         f'"t_ns":{t_ns}}}\n')
        if t_ns >= self._next_flush_ns:
            self._next_flush_ns = (t_ns // NS_PER_S + 1) * NS_PER_S
            self.flush()

    def event(self, ev: str, n: int, t_ns: int) -> None:
        """Fate of frame ``n``: ``backlog`` or one of :data:`DROP_EVENTS`."""
        self._buf.append(f'{{"ev":"{ev}","n":{n},"t_ns":{t_ns}}}\n')

    def flush(self) -> None:
        """Write the buffered lines and flush the file."""
        if self._f is None or not self._buf:
            return
        self._f.write("".join(self._buf))
        self.lines += len(self._buf)
        self._buf.clear()
        self._f.flush()

    def close(self) -> None:
        """Write the ``end`` line, flush and close (idempotent)."""
        if self._f is not None:
            self._buf.append(f'{{"ev":"end","n":{self._made},"t_ns":{self._t_ns}}}\n')
            self.flush()
            self._f.close()
            self._f = None


FATES = ("tx", "store", "backlog", *DROP_EVENTS)
_FATE_CODE = {f: k for k, f in enumerate(FATES)}
_HANDED = (_FATE_CODE["tx"], _FATE_CODE["backlog"])


def frame_key(seq: int, msgid: int, crc: int) -> int:
    """One integer for (seq, msgid, crc): what identifies a frame on the ground."""
    return seq | (msgid << 8) | (crc << 32)


@dataclass(frozen=True, slots=True)
class SentFrame:
    """One frame of the downlink log, with its fate."""

    boot: int
    n: int
    seq: int
    msgid: int
    crc: int
    t_ns: int
    fate: str  # "tx", "store" (never left), "backlog", or one of DROP_EVENTS
    fate_t_ns: int

    @property
    def handed_to_socket(self) -> bool:
        """True when the link passed the frame to the socket (it should be on the ground)."""
        return self.fate in ("tx", "backlog")


@dataclass
class DownlinkRecord:
    """A downlink log read back: frames in the order they were made, boot after boot.

    Stored as compact arrays (a 7-day log holds some 27 million frames): frame ``i``
    has ``key[i]`` (:func:`frame_key`), ``t_ns[i]``, ``boot[i]``, ``n[i]``, and its
    fate ``FATES[fate[i]]`` at ``fate_t_ns[i]``. :meth:`frame` builds one
    :class:`SentFrame`.
    """

    boots: list[dict[str, int]] = field(default_factory=list)
    #: per boot: True when its ``end`` line is there and counts its frames
    ended: list[bool] = field(default_factory=list)
    bad_lines: int = 0
    key: array = field(default_factory=lambda: array("Q"))
    t_ns: array = field(default_factory=lambda: array("q"))
    boot: array = field(default_factory=lambda: array("i"))
    n: array = field(default_factory=lambda: array("q"))
    fate: bytearray = field(default_factory=bytearray)
    fate_t_ns: array = field(default_factory=lambda: array("q"))

    def __len__(self) -> int:
        return len(self.key)

    def frame(self, i: int) -> SentFrame:
        k = self.key[i]
        return SentFrame(self.boot[i], self.n[i], k & 0xFF, (k >> 8) & 0xFFFFFF, k >> 32,
                         self.t_ns[i], FATES[self.fate[i]], self.fate_t_ns[i])

    @property
    def frames(self) -> list[SentFrame]:
        """Every frame as a :class:`SentFrame` (for small logs; use the arrays for big)."""
        return [self.frame(i) for i in range(len(self))]

    def handed_index(self) -> array:
        """Indices of the frames handed to the socket (fate ``tx`` or ``backlog``)."""
        a, b = _HANDED
        return array("q", (i for i, f in enumerate(self.fate) if f in (a, b)))

    def handed(self) -> list[SentFrame]:
        return [self.frame(i) for i in self.handed_index()]


def read_downlink_log(path: Path) -> DownlinkRecord:
    """Read a downlink log (see the module docstring). Raises ``FileNotFoundError``,
    ``ValueError`` for a file that is not a downlink log."""
    rec = DownlinkRecord()
    base = 0  # index of frame n = 0 of the current boot
    boot = -1
    key, tt, bb, nn, fate, ft = rec.key, rec.t_ns, rec.boot, rec.n, rec.fate, rec.fate_t_ns
    codes = _FATE_CODE
    with Path(path).open(encoding="ascii", errors="replace") as f:
        for lineno, line in enumerate(f, 1):
            try:
                d = json.loads(line)
                ev = d["ev"]
            except (ValueError, KeyError, TypeError):
                rec.bad_lines += 1  # a torn last line of a killed FSW
                continue
            if ev == "boot":
                if d.get("format") != FORMAT:
                    raise ValueError(f"{path}:{lineno}: downlink log format "
                                     f"{d.get('format')!r}, expected {FORMAT}")
                rec.boots.append(d)
                rec.ended.append(False)
                boot += 1
                base = len(key)
                continue
            if ev == "end" and boot >= 0:
                rec.ended[boot] = d.get("n") == len(key) - base
                continue
            if boot < 0:
                raise ValueError(f"{path}:{lineno}: no boot line before the first frame")
            try:
                if ev in ("tx", "store"):
                    n = int(d["n"])
                    if n != len(key) - base:
                        raise ValueError(f"frame number {n} out of order")
                    t = int(d["t_ns"])
                    key.append(frame_key(int(d["seq"]), int(d["msgid"]), int(d["crc"])))
                    tt.append(t)
                    bb.append(boot)
                    nn.append(n)
                    fate.append(codes[ev])
                    ft.append(t)
                else:
                    i = base + int(d["n"])
                    if not base <= i < len(key) or ev not in codes:
                        raise ValueError(f"event {ev!r} for an unknown frame")
                    fate[i] = codes[ev]
                    ft[i] = int(d["t_ns"])
            except (ValueError, KeyError, TypeError, OverflowError):
                rec.bad_lines += 1
    return rec


__all__ = ["DROP_EVENTS", "FATES", "DownlinkLog", "DownlinkRecord", "SentFrame", "frame_fields",
           "frame_key", "read_downlink_log"]
