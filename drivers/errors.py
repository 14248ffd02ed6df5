"""Bad-input handling shared by every decoder in :mod:`drivers`.

A decoder that meets bad bytes raises :class:`DecodeError` with a short
machine-readable ``reason`` (one of :data:`REASONS`) and a human-readable
``detail``. The bus loop never lets it escape: it calls the decoder through
:meth:`RejectCounters.guard`, which counts the reject per decoder and per
reason and returns ``None``. The counts go into telemetry
(:meth:`RejectCounters.as_pairs` fits ``FswStatus``/``SimStatus``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import ParamSpec, TypeVar

P = ParamSpec("P")
T = TypeVar("T")

#: Reason codes. A decoder may only raise one of these, so counts stay comparable.
REASONS: frozenset[str] = frozenset(
    {
        "length",        # wrong total length, short frame, length field mismatch
        "crc",           # CRC or checksum mismatch (or CRC required but absent)
        "sync",          # bad sync / magic / header-length bytes
        "framing",       # bad SLIP escape, unterminated frame
        "port",          # unknown CSP port
        "command",       # unknown action, table, parameter address or message id
        "range",         # value outside the device's range
        "nonfinite",     # NaN or infinity in a float field
        "stale_seq",     # sequence number (or GPS time) older than the last one
        "repeated_seq",  # sequence number (or GPS time) equal to the last one
        "fragment",      # CAN fragment out of order, lost, or overflowing
        "timeout",       # CAN fragments that never completed
        "address",       # frame not for us / bad CSP address field
    }
)


class DecodeError(ValueError):
    """Bad input bytes: ``reason`` is a code from :data:`REASONS`, ``detail`` says what."""

    def __init__(self, reason: str, detail: str) -> None:
        if reason not in REASONS:
            raise ValueError(f"DecodeError: unknown reason code {reason!r}")
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


class EncodeError(ValueError):
    """A message cannot be put on the wire (value outside the device's range, ...)."""


class RejectCounters:
    """Counts of rejected inputs per decoder name and per reason code.

    ``guard(name, fn, *args)`` calls ``fn``; a :class:`DecodeError` is counted
    under ``(name, reason)`` and turned into ``None``. Any other exception is a
    bug in the decoder and propagates.
    """

    def __init__(self) -> None:
        self._counts: dict[tuple[str, str], int] = {}

    def count(self, name: str, reason: str, n: int = 1) -> None:
        """Add ``n`` rejects of ``reason`` for decoder ``name``."""
        if reason not in REASONS:
            raise ValueError(f"RejectCounters: unknown reason code {reason!r}")
        if n < 0:
            raise ValueError(f"RejectCounters: negative count {n}")
        key = (name, reason)
        self._counts[key] = self._counts.get(key, 0) + n

    def guard(self, name: str, fn: Callable[P, T], *args: P.args, **kwargs: P.kwargs) -> T | None:
        """Run a decoder; count and swallow its :class:`DecodeError`."""
        try:
            return fn(*args, **kwargs)
        except DecodeError as exc:
            self.count(name, exc.reason)
            return None

    def get(self, name: str, reason: str | None = None) -> int:
        """Rejects of one decoder, for one reason or all of them."""
        if reason is not None:
            return self._counts.get((name, reason), 0)
        return sum(v for (n, _), v in self._counts.items() if n == name)

    @property
    def total(self) -> int:
        """All rejects of all decoders."""
        return sum(self._counts.values())

    def by_reason(self, name: str) -> dict[str, int]:
        """``{reason: count}`` of one decoder."""
        return {r: v for (n, r), v in self._counts.items() if n == name}

    def as_pairs(self) -> tuple[tuple[str, int], ...]:
        """Sorted ``(("decoder/reason", count), ...)`` for telemetry messages."""
        return tuple(sorted((f"{n}/{r}", v) for (n, r), v in self._counts.items()))

    def merge(self, other: RejectCounters) -> None:
        """Add another counter set into this one."""
        for (n, r), v in other._counts.items():
            self.count(n, r, v)

    def __repr__(self) -> str:
        return f"RejectCounters({dict(self.as_pairs())})"
