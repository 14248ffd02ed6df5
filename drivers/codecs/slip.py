"""SLIP framing (RFC 1055) with a resynchronising stream deframer.

Encoding: every frame is sent as ``END + escape(data) + END`` (the leading END
flushes line noise, as RFC 1055 recommends), where ``escape`` replaces END
(0xC0) by ESC ESC_END (0xDB 0xDC) and ESC (0xDB) by ESC ESC_ESC (0xDB 0xDD).

:class:`SlipDeframer` turns an arbitrary byte stream into frames. Bytes before
the first END are discarded (the receiver joined mid-frame), empty frames
(END END) are skipped, a bad escape or an over-long frame drops the frame and
the deframer resynchronises on the next END. Drops are counted.
"""

from __future__ import annotations

from drivers.errors import RejectCounters

END = 0xC0
ESC = 0xDB
ESC_END = 0xDC
ESC_ESC = 0xDD


def slip_encode(data: bytes) -> bytes:
    """One SLIP frame (with leading and trailing END) carrying ``data``."""
    body = bytes(data).replace(b"\xdb", b"\xdb\xdd").replace(b"\xc0", b"\xdb\xdc")
    return b"\xc0" + body + b"\xc0"


class SlipDeframer:
    """Incremental SLIP decoder for a byte stream.

    :param max_len: longest accepted decoded frame [bytes].
    :param counters: where to count drops (reasons ``framing`` and ``length``).
    :param name: decoder name in ``counters``.
    """

    def __init__(
        self, max_len: int = 1024, counters: RejectCounters | None = None, name: str = "slip"
    ) -> None:
        if max_len <= 0:
            raise ValueError(f"SlipDeframer: max_len must be positive, got {max_len}")
        self.max_len = max_len
        self.counters = counters if counters is not None else RejectCounters()
        self.name = name
        self._buf = bytearray()
        self._esc = False
        self._synced = False
        self._bad: str | None = None  # reason the current frame will be dropped

    def feed(self, data: bytes) -> list[bytes]:
        """Add received bytes; return the complete frames they finish."""
        out: list[bytes] = []
        for b in data:
            if not self._synced:
                if b == END:
                    self._synced = True
                continue
            if b == END:
                if self._bad is not None:
                    self.counters.count(self.name, self._bad)
                elif self._esc:
                    self.counters.count(self.name, "framing")
                elif self._buf:
                    out.append(bytes(self._buf))
                self._buf.clear()
                self._esc = False
                self._bad = None
                continue
            if self._bad is not None:
                continue
            if self._esc:
                self._esc = False
                if b == ESC_END:
                    b = END
                elif b == ESC_ESC:
                    b = ESC
                else:
                    self._bad = "framing"
                    continue
            elif b == ESC:
                self._esc = True
                continue
            if len(self._buf) >= self.max_len:
                self._bad = "length"
                self._buf.clear()
                continue
            self._buf.append(b)
        return out
