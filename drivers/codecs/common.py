"""Helpers shared by the device codecs: sequence checking and guarded decoding."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar

from drivers.errors import DecodeError, RejectCounters

M = TypeVar("M")


def check_finite(name: str, value: float) -> float:
    """Raise ``DecodeError("nonfinite")`` for NaN/inf; return ``value``."""
    if not math.isfinite(value):
        raise DecodeError("nonfinite", f"{name} is {value!r}")
    return value


def check_range(name: str, value: float, lo: float, hi: float) -> float:
    """Raise ``DecodeError("range")`` unless ``lo <= value <= hi``; return ``value``."""
    check_finite(name, value)
    if not lo <= value <= hi:
        raise DecodeError("range", f"{name}={value!r} outside [{lo}, {hi}]")
    return value


def check_unit(name: str, v: tuple[float, ...], tol: float) -> None:
    """Raise ``DecodeError("range")`` unless ``| |v| - 1 | <= tol``."""
    n = math.sqrt(sum(x * x for x in v))
    if abs(n - 1.0) > tol:
        raise DecodeError("range", f"{name} has norm {n:.6g}, expected 1 ± {tol}")


class SequenceChecker:
    """Rejects repeated and stale sequence numbers of one stream (modulo ``2**bits``).

    A number equal to the last accepted one is ``repeated_seq``; one that is
    behind it by less than half the range is ``stale_seq``. Anything ahead
    (by less than half the range) is accepted, so lost frames are tolerated.

    A corrupted frame that passes the frame checks (CSP 1.x over CAN has no CRC) can
    carry a number far ahead; accepting it would make every later good frame look
    stale. So ``resync_after`` consecutive stale numbers that advance among themselves
    are taken as the stream itself: the last of them is accepted and becomes the
    reference (``resyncs`` counts it). The frames rejected before are still counted.
    """

    def __init__(self, bits: int = 16, resync_after: int = 3) -> None:
        if bits <= 1:
            raise ValueError(f"SequenceChecker: bits must be > 1, got {bits}")
        if resync_after < 2:
            raise ValueError(f"SequenceChecker: resync_after must be >= 2, got {resync_after}")
        self.modulus = 1 << bits
        self.resync_after = resync_after
        self.last: int | None = None
        self.resyncs = 0
        self._behind: list[int] = []  # consecutive stale numbers, each ahead of the previous

    def _ahead(self, seq: int, ref: int) -> bool:
        return 0 < (seq - ref) % self.modulus < self.modulus // 2

    def check(self, seq: int) -> None:
        """Accept ``seq`` or raise :class:`DecodeError`; accepted numbers become the last."""
        if not 0 <= seq < self.modulus:
            raise DecodeError("range", f"sequence number {seq} outside 0..{self.modulus - 1}")
        if self.last is not None:
            d = (seq - self.last) % self.modulus
            if d == 0:
                raise DecodeError("repeated_seq", f"sequence number {seq} repeated")
            if d >= self.modulus // 2:
                if self._behind and not self._ahead(seq, self._behind[-1]):
                    self._behind.clear()
                self._behind.append(seq)
                if len(self._behind) < self.resync_after:
                    raise DecodeError("stale_seq", f"sequence number {seq} behind {self.last}")
                self.resyncs += 1
        self._behind.clear()
        self.last = seq

    def reset(self) -> None:
        """Forget the last number (e.g. after a device reboot)."""
        self.last = None
        self._behind.clear()


class Receiver:
    """Decoder + sequence check + reject counting, for use in a bus loop.

    ``Receiver(name, decode, counters)(data, **kw)`` calls
    ``decode(data, **kw) -> (message, seq)``, checks ``seq`` against the
    stream's :class:`SequenceChecker` and returns the message, or ``None``
    after counting the reject. It never raises on bad bytes.
    """

    def __init__(
        self,
        name: str,
        decode: Callable[..., tuple[M, int]],
        counters: RejectCounters,
        seq_bits: int | None = 16,
    ) -> None:
        self.name = name
        self.decode = decode
        self.counters = counters
        self.seq = SequenceChecker(seq_bits) if seq_bits is not None else None
        self.accepted = 0

    def _run(self, data: bytes, kw: dict[str, Any]) -> Any:
        msg, seq = self.decode(data, **kw)
        if self.seq is not None:
            self.seq.check(seq)
        return msg

    def __call__(self, data: bytes, **kw: Any) -> Any:
        out = self.counters.guard(self.name, self._run, data, kw)
        if out is not None:
            self.accepted += 1
        return out


def build(cls: Callable[..., M], **fields: Any) -> M:
    """Construct a message from decoded fields; a schema violation becomes a DecodeError."""
    from vleo_hil.messages import MessageError

    try:
        return cls(**fields)
    except MessageError as exc:
        raise DecodeError("range", str(exc)) from None
