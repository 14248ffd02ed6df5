"""NovAtel OEM719 GPS receiver: OEM7 binary log BESTXYZB (message ID 241).

From the NovAtel OEM7 Commands and Logs Reference Manual. Binary header
(28 bytes, little-endian)::

    off size field
    0   3    sync 0xAA 0x44 0x12
    3   1    header length (28)
    4   2    message ID (241 = BESTXYZ)
    6   1    message type (bits 5-6 format: 00 binary; bit 7 response)
    7   1    port address (0x20 = COM1)
    8   2    message length (body bytes, header and CRC excluded; 112)
    10  2    sequence (remaining logs of a multi-log group; 0)
    12  1    idle time (0.5 % units)
    13  1    time status (enum; 180 = FINESTEERING)
    14  2    GPS reference week
    16  4    milliseconds of the GPS week
    20  4    receiver status bits
    24  2    reserved
    26  2    receiver software build

BESTXYZ body (112 bytes)::

    0  P-sol status (enum u32)     4  pos type (enum u32)
    8  P-X, P-Y, P-Z (f64, m, ECEF) 32 σ P-X, σ P-Y, σ P-Z (f32, m)
    44 V-sol status (enum u32)     48 vel type (enum u32)
    52 V-X, V-Y, V-Z (f64, m/s)    76 σ V-X, σ V-Y, σ V-Z (f32, m/s)
    88 station id (char[4])        92 V-latency (f32, s)
    96 diff age (f32, s)           100 sol age (f32, s)
    104 #SVs tracked, #SVs in solution, #ggL1, #solnMultiSVs, reserved,
        ext sol stat, Galileo/BeiDou sig mask, GPS/GLONASS sig mask (u8 each)

followed by a 32-bit CRC, little-endian, over header and body:
NovAtel's ``CalculateBlockCRC32`` — reflected polynomial 0xEDB88320, initial
value 0, no final XOR. That is zlib's CRC-32 polynomial and reflection; only the
initial value and final XOR differ, so it is computed as
``zlib.crc32(data, 0xFFFFFFFF) ^ 0xFFFFFFFF`` (the tests check it against a
bit-by-bit CalculateBlockCRC32 and NovAtel's published BESTPOSA example).

Mapping to :class:`GpsSample`: ``valid`` ⇔ both solution statuses are
SOL_COMPUTED and the position type is not NONE; ``sigma_r_m`` is written to
each axis σ and read back as the RMS of the three. The frame carries GPS time,
not simulation time, so the decoder takes ``t_ns`` from the caller (the harness
maps GPS week/ms to simulation time through the run epoch).
"""

from __future__ import annotations

import math
import struct
import zlib

from drivers.codecs.common import build, check_finite, check_range
from drivers.errors import DecodeError, EncodeError, RejectCounters
from vleo_hil.messages import GpsSample

SYNC = b"\xaa\x44\x12"
HEADER_LEN = 28
MSG_ID_BESTXYZ = 241
BODY_LEN = 112
FRAME_LEN = HEADER_LEN + BODY_LEN + 4
PORT_COM1 = 0x20
TIME_FINESTEERING = 180
SOL_COMPUTED = 0
SOL_INSUFFICIENT_OBS = 1
POS_NONE = 0
POS_SINGLE = 16
VEL_DOPPLER = 8
MS_PER_WEEK = 604_800_000
MAX_POS_M = 5.0e7
MAX_VEL_MPS = 2.0e4
MAX_SIGMA = 1.0e6

#: Time status values of the OEM7 manual (Table "GPS Reference Time Status").
TIME_STATUS = frozenset({20, 60, 80, 100, 120, 130, 140, 160, 170, 180, 190, 200})
#: Solution status values (Table "Solution Status").
SOL_STATUS = frozenset({0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 13, 18, 19, 20, 22})
#: Position / velocity type values (Table "Position or Velocity Type").
POS_TYPES = frozenset({
    0, 1, 2, 8, 16, 17, 18, 19, 20, 32, 33, 34, 48, 49, 50, 51, 52, 53, 54, 55, 56, 57, 58, 59,
    61, 62, 63, 64, 65, 66, 67, 68, 69, 70, 71, 72, 73, 74, 75, 76, 77, 78, 79,
})

_HEADER = struct.Struct("<3sBHBBHHBBHIIHH")
_BODY = struct.Struct("<II3d3fII3d3f4sfff8B")
assert _HEADER.size == HEADER_LEN and _BODY.size == BODY_LEN


def novatel_crc32(data: bytes) -> int:
    """NovAtel CRC-32 (CalculateBlockCRC32): reflected 0xEDB88320, init 0, no final XOR."""
    # zlib returns ~update(~start): start ~0 makes the register begin at 0, and the
    # outer XOR undoes zlib's final inversion.
    return zlib.crc32(data, 0xFFFFFFFF) ^ 0xFFFFFFFF


def encode_bestxyz(
    msg: GpsSample,
    *,
    sigma_v_mps: float = 0.03,
    sv_count: int = 12,
    receiver_status: int = 0,
    sw_build: int = 16248,
) -> bytes:
    """One BESTXYZB frame (header, body, CRC) for a GPS solution."""
    if not 0 <= msg.gps_week <= 0xFFFF or not 0 <= msg.gps_ms < MS_PER_WEEK:
        raise EncodeError(f"oem719: GPS time week={msg.gps_week} ms={msg.gps_ms} out of range")
    for name, vec, lim in (("r_ECEF_m", msg.r_ECEF_m, MAX_POS_M),
                           ("v_ECEF_mps", msg.v_ECEF_mps, MAX_VEL_MPS)):
        if any(abs(x) > lim for x in vec):
            raise EncodeError(f"oem719: {name} component beyond ±{lim}")
    if not 0.0 <= msg.sigma_r_m <= MAX_SIGMA or not 0.0 <= sigma_v_mps <= MAX_SIGMA:
        raise EncodeError("oem719: sigma out of range")
    status = SOL_COMPUTED if msg.valid else SOL_INSUFFICIENT_OBS
    ptype, vtype = (POS_SINGLE, VEL_DOPPLER) if msg.valid else (POS_NONE, POS_NONE)
    n_sv = sv_count if msg.valid else 0
    s = msg.sigma_r_m
    body = _BODY.pack(
        status, ptype, *msg.r_ECEF_m, s, s, s, status, vtype, *msg.v_ECEF_mps,
        sigma_v_mps, sigma_v_mps, sigma_v_mps, b"0\x00\x00\x00", 0.0, 0.0, 0.0,
        n_sv, n_sv, n_sv, n_sv, 0, 0, 0, 0,
    )
    header = _HEADER.pack(
        SYNC, HEADER_LEN, MSG_ID_BESTXYZ, 0x00, PORT_COM1, BODY_LEN, 0, 0,
        TIME_FINESTEERING, msg.gps_week, msg.gps_ms, receiver_status, 0, sw_build,
    )
    frame = header + body
    return frame + struct.pack("<I", novatel_crc32(frame))


def decode_bestxyz(data: bytes, *, t_ns: int) -> tuple[GpsSample, int]:
    """Parse one BESTXYZB frame; returns ``(sample, gps_time_ms)``.

    ``gps_time_ms = week * 604800000 + ms`` serves as the sequence number for
    stale/repeated detection. ``t_ns`` is the sample's simulation time.
    """
    if len(data) < HEADER_LEN + 4:
        raise DecodeError("length", f"oem719: {len(data)} bytes, shorter than a header")
    if data[:3] != SYNC:
        raise DecodeError("sync", f"oem719: sync {data[:3].hex()}, expected aa4412")
    (_, hlen, msg_id, mtype, _port, mlen, _seq, _idle, tstat, week, ms, _rs, _res,
     _sw) = _HEADER.unpack_from(data)
    if hlen != HEADER_LEN:
        raise DecodeError("sync", f"oem719: header length {hlen}, expected {HEADER_LEN}")
    if len(data) != hlen + mlen + 4:
        raise DecodeError("length", f"oem719: {len(data)} bytes, header says {hlen + mlen + 4}")
    (crc,) = struct.unpack_from("<I", data, len(data) - 4)
    if novatel_crc32(data[:-4]) != crc:
        raise DecodeError("crc", "oem719: CRC-32 mismatch")
    if msg_id != MSG_ID_BESTXYZ:
        raise DecodeError("command", f"oem719: message ID {msg_id}, expected 241")
    if (mtype >> 5) & 0x3 != 0 or mtype & 0x80:
        raise DecodeError("command", f"oem719: message type {mtype:#04x} is not a binary log")
    if mlen != BODY_LEN:
        raise DecodeError("length", f"oem719: BESTXYZ body of {mlen} bytes, expected 112")
    if tstat not in TIME_STATUS:
        raise DecodeError("range", f"oem719: unknown time status {tstat}")
    if ms >= MS_PER_WEEK:
        raise DecodeError("range", f"oem719: {ms} ms beyond the end of the GPS week")
    f = _BODY.unpack_from(data, HEADER_LEN)
    p_stat, p_type, v_stat, v_type = f[0], f[1], f[8], f[9]
    for name, val, allowed in (("P-sol status", p_stat, SOL_STATUS), ("pos type", p_type,
                               POS_TYPES), ("V-sol status", v_stat, SOL_STATUS),
                               ("vel type", v_type, POS_TYPES)):
        if val not in allowed:
            raise DecodeError("range", f"oem719: unknown {name} {val}")
    r = (f[2], f[3], f[4])
    v = (f[10], f[11], f[12])
    sig_r = (f[5], f[6], f[7])
    for name, vec, lim in (("P", r, MAX_POS_M), ("V", v, MAX_VEL_MPS), ("σP", sig_r, MAX_SIGMA),
                           ("σV", (f[13], f[14], f[15]), MAX_SIGMA)):
        for axis, x in zip("XYZ", vec, strict=True):
            check_finite(f"oem719 {name}-{axis}", x)
            check_range(f"oem719 {name}-{axis}", abs(x), 0.0, lim)
    for k in range(17, 20):
        check_finite("oem719 latency/age", f[k])
    for x in sig_r:
        if x < 0:
            raise DecodeError("range", f"oem719: negative sigma {x}")
    valid = p_stat == SOL_COMPUTED and v_stat == SOL_COMPUTED and p_type != POS_NONE
    sigma = math.sqrt(sum(x * x for x in sig_r) / 3.0)
    msg = build(GpsSample, t_ns=t_ns, r_ECEF_m=r, v_ECEF_mps=v, gps_week=week, gps_ms=ms,
                valid=valid, sigma_r_m=sigma)
    return msg, week * MS_PER_WEEK + ms


class Oem7Deframer:
    """Splits an OEM7 binary byte stream into frames, resynchronising on the sync bytes.

    A candidate frame whose CRC fails (or whose header is implausible) is
    counted and the search restarts one byte after its sync, so garbage and
    truncated frames never hide the next good frame.
    """

    def __init__(self, counters: RejectCounters | None = None, name: str = "oem7",
                 max_body: int = 1024) -> None:
        self.counters = counters if counters is not None else RejectCounters()
        self.name = name
        self.max_body = max_body
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[bytes]:
        """Add received bytes; return the complete, CRC-checked frames."""
        self._buf += data
        out: list[bytes] = []
        buf = self._buf
        while True:
            i = buf.find(SYNC)
            if i < 0:
                keep = 2 if buf.endswith(b"\xaa\x44") else 1 if buf.endswith(b"\xaa") else 0
                del buf[: len(buf) - keep]
                break
            if i:
                del buf[:i]
            if len(buf) < 10:
                break
            hlen = buf[3]
            mlen = int.from_bytes(buf[8:10], "little")
            if not 28 <= hlen <= 64 or mlen > self.max_body:
                self.counters.count(self.name, "sync")
                del buf[:1]
                continue
            n = hlen + mlen + 4
            if len(buf) < n:
                # a false sync with a plausible length would hold the stream up until n
                # bytes arrive: if a later sync already starts a complete, CRC-valid
                # frame, this candidate is garbage
                j = self._later_complete_frame(buf)
                if j is None:
                    break
                self.counters.count(self.name, "sync")
                del buf[:j]
                continue
            cand = bytes(buf[:n])
            if novatel_crc32(cand[:-4]) != int.from_bytes(cand[-4:], "little"):
                self.counters.count(self.name, "crc")
                del buf[:1]
                continue
            out.append(cand)
            del buf[:n]
        return out

    @staticmethod
    def _later_complete_frame(buf: bytearray) -> int | None:
        j = buf.find(SYNC, 1)
        while j >= 0:
            if len(buf) - j >= 10:
                n = buf[j + 3] + int.from_bytes(buf[j + 8 : j + 10], "little") + 4
                if len(buf) - j >= n and novatel_crc32(bytes(buf[j : j + n - 4])) == (
                    int.from_bytes(buf[j + n - 4 : j + n], "little")
                ):
                    return j
            j = buf.find(SYNC, j + 1)
        return None
