"""GomSpace-style remote parameter ("rparam") protocol on a CSP port.

GomSpace subsystems expose their configuration and telemetry as parameter
tables read and written with the rparam protocol on CSP port 7. A query (big-
endian, as in GomSpace's ``gs_rparam_query_t``) is::

    action:u8 | table_id:u8 | length:u16 | checksum:u16 | seq:u16 | total:u16 | payload

``action`` is GET (0x00), REPLY (0x55) or SET (0xFF). For GET the payload is
a list of u16 parameter addresses (empty = the whole table); for REPLY and
SET it is ``addr:u16 | value`` items, each value in network byte order with
the size of its type. ``length`` is the payload size. ``checksum`` is the
table checksum (here a Fletcher-16 of the table definition, see
:meth:`Table.checksum`) or the magic 0xB00B ("do not check"). ``seq``/``total``
number the reply packets of a multi-packet reply (one packet here: both are
the item count).

The tables of each device (addresses, types, scales) are our own: GomSpace
does not publish them for the NanoTorque/NanoSense parts. See
docs/protocols.md. Every table carries a ``seq`` u16 item (a per-stream
message counter used for stale/repeated detection) and a ``t_ns`` u64 item (the
sample time in simulation nanoseconds; in the HIL the devices are time-synced).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from drivers.errors import DecodeError, EncodeError

GS_CSP_PORT_RPARAM = 7
RPARAM_GET = 0x00
RPARAM_REPLY = 0x55
RPARAM_SET = 0xFF
MAGIC_CHECKSUM = 0xB00B
ACTIONS = {RPARAM_GET: "GET", RPARAM_REPLY: "REPLY", RPARAM_SET: "SET"}

HEADER = struct.Struct(">BBHHHH")
#: Largest rparam payload a CSP-over-CAN packet carries (MTU 256 - header).
MAX_PAYLOAD = 256 - HEADER.size - 4

_INT_LIMITS = {
    "B": (0, 0xFF), "H": (0, 0xFFFF), "I": (0, 0xFFFFFFFF), "Q": (0, 2**64 - 1),
    "b": (-0x80, 0x7F), "h": (-0x8000, 0x7FFF), "i": (-(2**31), 2**31 - 1),
    "q": (-(2**63), 2**63 - 1),
}
#: GomSpace param type codes, used in the table checksum.
_TYPE_CODE = {"B": 0, "H": 1, "I": 2, "Q": 3, "b": 4, "h": 5, "i": 6, "q": 7, "f": 12, "d": 13}


def fletcher16(data: bytes) -> int:
    """Fletcher-16 checksum (modulo 255 sums), as GomSpace uses for table checksums."""
    s1 = s2 = 0
    for b in data:
        s1 = (s1 + b) % 255
        s2 = (s2 + s1) % 255
    return (s2 << 8) | s1


@dataclass(frozen=True, slots=True)
class Param:
    """One table row.

    Integer rows (``fmt`` in ``BHIQbhiq``) without ``scale`` carry raw integers;
    with ``scale`` they carry a physical value ``raw * scale + offset`` (scale
    in physical units per LSB). Float rows (``f``, ``d``) carry the value itself.
    ``lo``/``hi`` are the physical limits checked on encode and decode.
    """

    addr: int
    name: str
    fmt: str
    scale: float | None = None
    offset: float = 0.0
    lo: float | None = None
    hi: float | None = None

    def __post_init__(self) -> None:
        if self.fmt not in _TYPE_CODE:
            raise ValueError(f"Param {self.name}: unsupported type {self.fmt!r}")
        if not 0 <= self.addr <= 0xFFFF:
            raise ValueError(f"Param {self.name}: address {self.addr} outside u16")
        if (self.lo is None) != (self.hi is None):
            raise ValueError(f"Param {self.name}: give both lo and hi, or neither")
        if self.lo is not None and self.hi is not None and not self.is_float:
            rlo, rhi = _INT_LIMITS[self.fmt]
            s, o = (1.0, 0.0) if self.scale is None else (self.scale, self.offset)
            raw = sorted(((self.lo - o) / s, (self.hi - o) / s))
            if raw[0] < rlo - 0.5 or raw[1] > rhi + 0.5:
                raise ValueError(f"Param {self.name}: limits do not fit type {self.fmt!r}")

    @property
    def size(self) -> int:
        return struct.calcsize(">" + self.fmt)

    @property
    def is_float(self) -> bool:
        return self.fmt in "fd"

    def limits(self) -> tuple[float, float]:
        """Physical (or raw integer) limits of the row."""
        if self.lo is not None and self.hi is not None:
            return self.lo, self.hi
        if self.is_float:
            return -math.inf, math.inf
        rlo, rhi = _INT_LIMITS[self.fmt]
        if self.scale is None:
            return rlo, rhi
        a, b = rlo * self.scale + self.offset, rhi * self.scale + self.offset
        return min(a, b), max(a, b)

    def pack(self, value: float) -> bytes:
        """Value bytes (network order); raises :class:`EncodeError` if out of range."""
        lo, hi = self.limits()
        if isinstance(value, bool):
            value = int(value)
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            raise EncodeError(f"{self.name}: not a finite number: {value!r}")
        if not lo <= value <= hi:
            raise EncodeError(f"{self.name}={value!r} outside [{lo}, {hi}]")
        if self.is_float:
            out = struct.pack(">" + self.fmt, value)
            if self.fmt == "f" and not math.isfinite(struct.unpack(">f", out)[0]):
                raise EncodeError(f"{self.name}={value!r} overflows float32")
            return out
        if self.scale is None:
            if value != int(value):
                raise EncodeError(f"{self.name}: expected an integer, got {value!r}")
            raw = int(value)
        else:
            raw = round((value - self.offset) / self.scale)
            # rounding must not step outside the physical limits
            a, b = sorted(((lo - self.offset) / self.scale, (hi - self.offset) / self.scale))
            raw = min(max(raw, math.ceil(a - 1e-9)), math.floor(b + 1e-9))
        rlo, rhi = _INT_LIMITS[self.fmt]
        raw = min(max(raw, rlo), rhi)
        return struct.pack(">" + self.fmt, raw)

    def _scaled(self, raw: int) -> float:
        """``raw * scale + offset``, dividing by 1/scale when that is an integer.

        (1000 * 1e-7 is 9.999999999999999e-05 in floating point, 1000 / 1e7 is 1e-4.)
        """
        assert self.scale is not None
        inv = 1.0 / self.scale
        if abs(inv - round(inv)) <= 1e-9 * abs(inv):
            return raw / round(inv) + self.offset
        return raw * self.scale + self.offset

    def unpack(self, data: bytes) -> float | int:
        """Inverse of :meth:`pack`; raises :class:`DecodeError` (range, nonfinite)."""
        (raw,) = struct.unpack(">" + self.fmt, data)
        if self.is_float:
            value = float(raw)
            if not math.isfinite(value):
                raise DecodeError("nonfinite", f"{self.name} is {value!r}")
        elif self.scale is None:
            value = int(raw)
        else:
            value = self._scaled(raw)
        lo, hi = self.limits()
        slack = 0.0 if self.scale is None else abs(self.scale) * 1e-6  # float rounding of raw*scale
        if not lo - slack <= value <= hi + slack:
            raise DecodeError("range", f"{self.name}={value!r} outside [{lo}, {hi}]")
        return min(max(value, lo), hi)


class Table:
    """A parameter table: id, rows, and the GET/SET/REPLY codecs of its queries."""

    def __init__(self, table_id: int, name: str, params: Iterable[Param]) -> None:
        self.table_id = table_id
        self.name = name
        self.params = tuple(params)
        self.by_addr = {p.addr: p for p in self.params}
        self.by_name = {p.name: p for p in self.params}
        if len(self.by_addr) != len(self.params) or len(self.by_name) != len(self.params):
            raise ValueError(f"Table {name}: duplicate address or name")
        spec = b"".join(
            struct.pack(">HBB", p.addr, _TYPE_CODE[p.fmt], p.size) for p in self.params
        )
        self.checksum = fletcher16(bytes([table_id]) + spec)

    def _header(self, action: int, length: int, n_items: int) -> bytes:
        return HEADER.pack(action, self.table_id, length, self.checksum, n_items, n_items)

    def encode_get(self, names: Iterable[str] | None = None) -> bytes:
        """GET query for some rows (default: the whole table, ``length = 0``)."""
        addrs = [] if names is None else [self.by_name[n].addr for n in names]
        body = b"".join(struct.pack(">H", a) for a in addrs)
        return self._header(RPARAM_GET, len(body), len(addrs)) + body

    def encode_values(self, action: int, values: Mapping[str, float]) -> bytes:
        """SET or REPLY query carrying every row of the table, in table order."""
        if action not in (RPARAM_SET, RPARAM_REPLY):
            raise ValueError(f"Table {self.name}: action {action:#x} carries no values")
        missing = set(self.by_name) - set(values)
        extra = set(values) - set(self.by_name)
        if missing or extra:
            raise EncodeError(
                f"{self.name}: values do not match the table "
                f"(missing {sorted(missing)}, unexpected {sorted(extra)})"
            )
        body = b"".join(
            struct.pack(">H", p.addr) + p.pack(values[p.name]) for p in self.params
        )
        return self._header(action, len(body), len(self.params)) + body

    def _check_header(self, data: bytes, action: int) -> bytes:
        if len(data) < HEADER.size:
            raise DecodeError("length", f"{self.name}: {len(data)} bytes, header needs 10")
        act, tid, length, checksum, _seq, _total = HEADER.unpack_from(data)
        if act != action:
            raise DecodeError(
                "command", f"{self.name}: action {act:#04x}, expected {ACTIONS[action]}"
            )
        if tid != self.table_id:
            raise DecodeError("command", f"{self.name}: table {tid}, expected {self.table_id}")
        if checksum not in (self.checksum, MAGIC_CHECKSUM):
            raise DecodeError("crc", f"{self.name}: table checksum {checksum:#06x} mismatch")
        body = data[HEADER.size :]
        if length != len(body):
            raise DecodeError("length", f"{self.name}: length field {length}, body {len(body)}")
        return body

    def decode_get(self, data: bytes) -> tuple[str, ...]:
        """Row names asked for by a GET query (all rows for a full-table GET)."""
        body = self._check_header(data, RPARAM_GET)
        if len(body) % 2:
            raise DecodeError("length", f"{self.name}: odd GET address list")
        if not body:
            return tuple(self.by_name)
        names = []
        for (addr,) in struct.iter_unpack(">H", body):
            p = self.by_addr.get(addr)
            if p is None:
                raise DecodeError("command", f"{self.name}: unknown address {addr:#06x}")
            names.append(p.name)
        return tuple(names)

    def decode_values(self, data: bytes, action: int) -> dict[str, float | int]:
        """Values of a SET or REPLY query; every row must be present exactly once."""
        body = self._check_header(data, action)
        out: dict[str, float | int] = {}
        i = 0
        while i < len(body):
            if i + 2 > len(body):
                raise DecodeError("length", f"{self.name}: truncated item address")
            (addr,) = struct.unpack_from(">H", body, i)
            p = self.by_addr.get(addr)
            if p is None:
                raise DecodeError("command", f"{self.name}: unknown address {addr:#06x}")
            if p.name in out:
                raise DecodeError("command", f"{self.name}: {p.name} given twice")
            j = i + 2 + p.size
            if j > len(body):
                raise DecodeError("length", f"{self.name}: truncated value of {p.name}")
            out[p.name] = p.unpack(body[i + 2 : j])
            i = j
        if len(out) != len(self.params):
            missing = sorted(set(self.by_name) - set(out))
            raise DecodeError("length", f"{self.name}: missing items {missing}")
        return out


def expect_port(dport: int, port: int = GS_CSP_PORT_RPARAM) -> None:
    """Raise ``DecodeError("port")`` unless a packet arrived on ``port``."""
    if dport != port:
        raise DecodeError("port", f"packet on CSP port {dport}, expected {port}")
