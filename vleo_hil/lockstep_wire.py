"""The lockstep tick and ack on the wire: one fixed binary layout, versioned.

The fields are those of :class:`~vleo_hil.messages.ClockTick` and
:class:`~vleo_hil.messages.ClockAck` (the schema); this is their form on
``vleo/clock/tick`` and ``vleo/clock/ack``, where JSON and the dataclass checks cost
more than the rest of the protocol (docs/tick_budget.md). Layout (little-endian,
docs/architecture.md "Lockstep protocol"):

====== ===== ==========================================================
offset type  field
====== ===== ==========================================================
0      u8    version (:data:`VERSION`)
1      u8    kind: 1 tick, 2 ack
2      u8    flags: bit 0 ``final`` (tick); the other bits are 0
3      u8    number of links ``n``
4      u16   length ``L`` of the names block
6      i64   ``seq`` (>= 0)
14     i64   ``t_ns`` (>= 0)
22     i64   ``cycle_ns`` (ack; 0 in a tick) (>= 0)
30     L     names block: per link a u8 length and that many ASCII bytes
30+L   8 n   per link (same order) the cumulative frame count, i64 (>= 0)
====== ===== ==========================================================

A message is exactly ``30 + L + 8 n`` bytes. The names block of a run is the same from
tick to tick, so its parse is cached by its bytes: a decode is a cache look-up and
two ``struct`` unpacks. :func:`read_header` reads only the fixed part (what the
supervisor's watchdog needs). Every malformed input raises :class:`WireError` (a
:class:`~vleo_hil.messages.MessageError`) saying what is wrong, never anything else.
"""

from __future__ import annotations

import numbers
import struct
from typing import NamedTuple

from vleo_hil.messages import MessageError

#: layout version (byte 0); a message of another version is rejected
VERSION = 1
KIND_TICK = 1
KIND_ACK = 2
FLAG_FINAL = 0x01

_HEADER = struct.Struct("<BBBBHqqq")
HEADER_BYTES = _HEADER.size  # 30
MAX_LINKS = 255
_MAX_NAME = 255
_INT64_MAX = (1 << 63) - 1
#: parsed names blocks (names tuple, counts struct), by the block's bytes; bounded so that
#: a stream of distinct junk cannot grow it without end
_NAMES_CACHE: dict[bytes, tuple[tuple[str, ...], struct.Struct]] = {}
_NAMES_CACHE_MAX = 64
#: encoded names blocks, by the names tuple
_BLOCK_CACHE: dict[tuple[str, ...], tuple[bytes, struct.Struct]] = {}


class WireError(MessageError):
    """A tick or ack could not be encoded or decoded: ``reason`` is the short class
    (``length``, ``version``, ``kind``, ``flags``, ``range``, ``names``; ``encode`` for a
    value that has no wire form), the text says what exactly."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"lockstep wire: {reason}: {detail}")
        self.reason = reason


class Header(NamedTuple):
    """The fixed part of a tick or ack."""

    kind: int
    seq: int
    t_ns: int
    cycle_ns: int
    final: bool
    n_links: int
    names_len: int


class Tick(NamedTuple):
    seq: int
    t_ns: int
    tx_counts: dict[str, int]
    final: bool


class Ack(NamedTuple):
    seq: int
    t_ns: int
    tx_counts: dict[str, int]
    cycle_ns: int


def _block(names: tuple[str, ...]) -> tuple[bytes, struct.Struct]:
    got = _BLOCK_CACHE.get(names)
    if got is not None:
        return got
    if len(names) > MAX_LINKS:
        raise WireError("encode", f"{len(names)} links, at most {MAX_LINKS}")
    parts = []
    for name in names:
        if not isinstance(name, str) or not name or not name.isascii():
            raise WireError("encode", f"link name {name!r}: 1-{_MAX_NAME} ASCII "
                            "characters")
        raw = name.encode("ascii")
        if len(raw) > _MAX_NAME:
            raise WireError("encode", f"link name {name!r}: 1-{_MAX_NAME} ASCII "
                            "characters")
        parts.append(bytes((len(raw),)) + raw)
    block = b"".join(parts)
    got = (block, struct.Struct(f"<{len(names)}q"))
    if len(_BLOCK_CACHE) < _NAMES_CACHE_MAX:
        _BLOCK_CACHE[names] = got
    return got


def _int(what: str, v: object, hi: int = _INT64_MAX) -> int:
    if type(v) is not int:  # a numpy integer is one too; a bool or a float is not
        if isinstance(v, bool) or not isinstance(v, numbers.Integral):
            raise WireError("encode", f"{what} must be an integer in [0, {hi}], got {v!r}")
        v = int(v)
    if not 0 <= v <= hi:
        raise WireError("encode", f"{what} must be an integer in [0, {hi}], got {v!r}")
    return v


def _encode(kind: int, seq: int, t_ns: int, counts: dict[str, int], flags: int,
            cycle_ns: int) -> bytes:
    if not isinstance(counts, dict):
        raise WireError("encode", f"tx_counts must be a dict, got {counts!r}")
    try:
        names = tuple(sorted(counts))
    except TypeError:
        raise WireError("encode", f"link names must be strings, got {list(counts)}") \
            from None
    block, cs = _block(names)
    values = [_int(f"tx_counts[{n!r}]", counts[n]) for n in names]
    try:
        head = _HEADER.pack(VERSION, kind, flags, len(names), len(block),
                            _int("seq", seq), _int("t_ns", t_ns), _int("cycle_ns", cycle_ns))
    except struct.error as exc:  # pragma: no cover - ranges checked above
        raise WireError("encode", f"{exc}") from None
    return head + block + cs.pack(*values)


def encode_tick(seq: int, t_ns: int, tx_counts: dict[str, int], final: bool) -> bytes:
    """The tick (``tx_counts``: the simulator's cumulative frames sent per link)."""
    if type(final) is not bool:
        raise WireError("encode", f"final must be a bool, got {final!r}")
    return _encode(KIND_TICK, seq, t_ns, tx_counts, FLAG_FINAL if final else 0, 0)


def encode_ack(seq: int, t_ns: int, tx_counts: dict[str, int], cycle_ns: int) -> bytes:
    """The ack (``tx_counts``: the FSW's cumulative frames sent per link)."""
    return _encode(KIND_ACK, seq, t_ns, tx_counts, 0, cycle_ns)


def read_header(raw: bytes) -> Header:
    """The fixed part only (kind, seq, time, final): checks the version and the kind,
    and that the message is at least a header long; the rest is not read."""
    if len(raw) < HEADER_BYTES:
        raise WireError("length", f"{len(raw)} bytes, a header is {HEADER_BYTES}")
    ver, kind, flags, n, names_len, seq, t_ns, cycle_ns = _HEADER.unpack_from(raw)
    if ver != VERSION:
        raise WireError("version", f"version {ver}, this side reads {VERSION}")
    if kind not in (KIND_TICK, KIND_ACK):
        raise WireError("kind", f"unknown kind {kind}")
    if flags & ~FLAG_FINAL or (kind == KIND_ACK and flags):
        raise WireError("flags", f"unknown flags 0x{flags:02x}")
    if seq < 0 or t_ns < 0 or cycle_ns < 0:
        raise WireError("range", f"negative seq, t_ns or cycle_ns ({seq}, {t_ns}, "
                        f"{cycle_ns})")
    if kind == KIND_TICK and cycle_ns:
        raise WireError("range", f"a tick with cycle_ns {cycle_ns}")
    return Header(kind, seq, t_ns, cycle_ns, bool(flags & FLAG_FINAL), n, names_len)


def _names(block: bytes, n: int) -> tuple[tuple[str, ...], struct.Struct]:
    got = _NAMES_CACHE.get(block)
    if got is not None:
        return got
    names: list[str] = []
    i = 0
    for _ in range(n):
        if i >= len(block):
            raise WireError("names", f"names block ends after {len(names)} of {n} names")
        k = block[i]
        name = block[i + 1:i + 1 + k]
        if k == 0 or len(name) != k:
            raise WireError("names", f"name {len(names)}: bad length {k}")
        if not name.isascii():
            raise WireError("names", f"name {len(names)}: not ASCII")
        names.append(name.decode("ascii"))
        i += 1 + k
    if i != len(block):
        raise WireError("names", f"{len(block) - i} bytes after the {n} names")
    if len(set(names)) != n:
        raise WireError("names", f"a link named twice in {names}")
    got = (tuple(names), struct.Struct(f"<{n}q"))
    if len(_NAMES_CACHE) >= _NAMES_CACHE_MAX:
        _NAMES_CACHE.clear()
    _NAMES_CACHE[block] = got
    return got


def _decode(raw: bytes, kind: int) -> tuple[Header, dict[str, int]]:
    h = read_header(raw)
    if h.kind != kind:
        raise WireError("kind", f"expected {'a tick' if kind == KIND_TICK else 'an ack'}, "
                        f"got kind {h.kind}")
    size = HEADER_BYTES + h.names_len + 8 * h.n_links
    if len(raw) != size:
        raise WireError("length", f"{len(raw)} bytes, the header says {size}")
    end = HEADER_BYTES + h.names_len
    names, cs = _names(raw[HEADER_BYTES:end], h.n_links)
    counts = cs.unpack_from(raw, end)
    if any(c < 0 for c in counts):
        raise WireError("range", f"a negative frame count in {counts}")
    return h, dict(zip(names, counts, strict=True))


def decode_tick(raw: bytes) -> Tick:
    """A tick; :class:`WireError` for anything else or anything malformed."""
    h, counts = _decode(raw, KIND_TICK)
    return Tick(h.seq, h.t_ns, counts, h.final)


def decode_ack(raw: bytes) -> Ack:
    """An ack; :class:`WireError` for anything else or anything malformed."""
    h, counts = _decode(raw, KIND_ACK)
    return Ack(h.seq, h.t_ns, counts, h.cycle_ns)


__all__ = ["FLAG_FINAL", "HEADER_BYTES", "KIND_ACK", "KIND_TICK", "MAX_LINKS", "VERSION",
           "Ack", "Header", "Tick", "WireError", "decode_ack", "decode_tick", "encode_ack",
           "encode_tick", "read_header"]
