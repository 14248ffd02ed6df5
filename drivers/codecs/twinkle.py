"""arcsec Twinkle star tracker over UART: SLIP frames with a CRC-32, request/telemetry.

The public arcsec Sagitta interface is the closest reference: binary frames
in SLIP framing, an address byte, a frame type, a telemetry id, little-endian
fields and a 32-bit CRC. The layout here is our own (see docs/protocols.md)::

    addr:u8 | type:u8 | tm_id:u8 | seq:u16 | payload | crc:u32        (little-endian)

``crc`` is CRC-32/ISO-HDLC (the zlib/Ethernet CRC, check value 0xCBF43926)
over every byte before it. ``type`` 0x01 is a telemetry request (no payload),
0x02 a telemetry reply. Telemetry id 0x18 is the attitude solution::

    t_ns:u64 | q0:f32 | q1:f32 | q2:f32 | q3:f32 | valid:u8 | star_count:u8

``q = q_ECI2S`` (scalar first). A valid solution must be a unit quaternion
within 1e-4; every component of any solution must be finite and within ±1.
"""

from __future__ import annotations

import binascii
import struct

from drivers.codecs.common import build, check_finite, check_range, check_unit
from drivers.codecs.slip import slip_encode
from drivers.errors import DecodeError, EncodeError
from vleo_hil.messages import StarTrackerSample

TYPE_REQUEST = 0x01
TYPE_REPLY = 0x02
TM_SOLUTION = 0x18
QUAT_TOL = 1e-4

_HEAD = struct.Struct("<BBBH")
_SOLUTION = struct.Struct("<Q4fBB")
_CRC = struct.Struct("<I")
REQUEST_LEN = _HEAD.size + _CRC.size
SOLUTION_LEN = _HEAD.size + _SOLUTION.size + _CRC.size


def crc32(data: bytes) -> int:
    """CRC-32/ISO-HDLC of ``data`` (reflected 0xEDB88320, init and final XOR 0xFFFFFFFF)."""
    return binascii.crc32(data) & 0xFFFFFFFF


def _seal(body: bytes) -> bytes:
    return body + _CRC.pack(crc32(body))


def _open(data: bytes, expect_len: int, addr: int | None, ftype: int) -> tuple[int, int]:
    """Check length, CRC, address, type and telemetry id; return ``(addr, seq)``."""
    if len(data) != expect_len:
        raise DecodeError("length", f"twinkle: frame of {len(data)} bytes, expected {expect_len}")
    (crc,) = _CRC.unpack_from(data, len(data) - 4)
    if crc32(data[:-4]) != crc:
        raise DecodeError("crc", "twinkle: CRC-32 mismatch")
    a, t, tm, seq = _HEAD.unpack_from(data)
    if addr is not None and a != addr:
        raise DecodeError("address", f"twinkle: address {a}, expected {addr}")
    if t != ftype:
        raise DecodeError("command", f"twinkle: frame type {t:#04x}, expected {ftype:#04x}")
    if tm != TM_SOLUTION:
        raise DecodeError("command", f"twinkle: unknown telemetry id {tm:#04x}")
    return a, seq


def _check_seq(seq: int) -> None:
    if isinstance(seq, bool) or not isinstance(seq, int) or not 0 <= seq <= 0xFFFF:
        raise EncodeError(f"twinkle: sequence number {seq!r} outside u16")


def encode_request(tracker_id: int, seq: int) -> bytes:
    """Unframed telemetry request for the attitude solution."""
    _check_seq(seq)
    return _seal(_HEAD.pack(tracker_id, TYPE_REQUEST, TM_SOLUTION, seq))


def decode_request(data: bytes, *, tracker_id: int | None = None) -> tuple[int, int]:
    """Check an unframed request; return ``(tracker_id, seq)``."""
    return _open(data, REQUEST_LEN, tracker_id, TYPE_REQUEST)


def encode_solution(msg: StarTrackerSample, seq: int) -> bytes:
    """Unframed attitude-solution reply (``seq``: the tracker's u16 telemetry counter)."""
    _check_seq(seq)
    if not 0 <= msg.tracker_id <= 0xFF or not 0 <= msg.star_count <= 0xFF:
        raise EncodeError("twinkle: tracker_id and star_count must fit a byte")
    if any(abs(c) > 1.0 + 1e-6 for c in msg.q_ECI2S):
        raise EncodeError(f"twinkle: quaternion component outside ±1: {msg.q_ECI2S}")
    if msg.valid:
        try:
            check_unit("q_ECI2S", msg.q_ECI2S, QUAT_TOL)
        except DecodeError as exc:
            raise EncodeError(
                f"twinkle: valid solution needs a unit quaternion ({exc.detail})"
            ) from None
    body = _HEAD.pack(msg.tracker_id, TYPE_REPLY, TM_SOLUTION, seq) + _SOLUTION.pack(
        msg.t_ns, *msg.q_ECI2S, int(msg.valid), msg.star_count
    )
    return _seal(body)


def decode_solution(
    data: bytes, *, tracker_id: int | None = None
) -> tuple[StarTrackerSample, int]:
    """Inverse of :func:`encode_solution`; returns ``(sample, seq)``."""
    addr, seq = _open(data, SOLUTION_LEN, tracker_id, TYPE_REPLY)
    t_ns, q0, q1, q2, q3, valid, stars = _SOLUTION.unpack_from(data, _HEAD.size)
    q = (q0, q1, q2, q3)
    for i, c in enumerate(q):
        check_finite(f"q_ECI2S[{i}]", c)
        check_range(f"q_ECI2S[{i}]", c, -1.0 - 1e-6, 1.0 + 1e-6)
    if valid not in (0, 1):
        raise DecodeError("range", f"twinkle: valid byte {valid}")
    if valid:
        check_unit("q_ECI2S", q, QUAT_TOL)
    msg = build(StarTrackerSample, t_ns=t_ns, tracker_id=addr, q_ECI2S=q, valid=bool(valid),
                star_count=stars)
    return msg, seq


def frame(unframed: bytes) -> bytes:
    """SLIP-frame an encoded request or reply for the UART."""
    return slip_encode(unframed)


__all__ = [
    "REQUEST_LEN", "SOLUTION_LEN", "TM_SOLUTION", "TYPE_REPLY", "TYPE_REQUEST", "crc32",
    "decode_request", "decode_solution", "encode_request", "encode_solution", "frame",
]
