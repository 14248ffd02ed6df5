"""GomSpace NanoSense M315 magnetometer: rparam telemetry table on CSP port 7.

Telemetry table 2 (GET / REPLY): field in the sensor frame per axis, int32 in
10 pT (range ±1 mT), temperature int16 in 0.01 °C (−60 .. 125 °C), status byte.
"""

from __future__ import annotations

from drivers.codecs.common import build
from drivers.codecs.rparam import GS_CSP_PORT_RPARAM, RPARAM_REPLY, Param, Table
from vleo_hil.messages import MagnetometerSample

PORT = GS_CSP_PORT_RPARAM
MAX_FIELD_T = 1e-3

TELEMETRY = Table(2, "m315.telemetry", [
    Param(0x00, "t_ns", "Q"),
    Param(0x08, "seq", "H"),
    Param(0x0A, "B_x_T", "i", scale=1e-11, lo=-MAX_FIELD_T, hi=MAX_FIELD_T),
    Param(0x0E, "B_y_T", "i", scale=1e-11, lo=-MAX_FIELD_T, hi=MAX_FIELD_T),
    Param(0x12, "B_z_T", "i", scale=1e-11, lo=-MAX_FIELD_T, hi=MAX_FIELD_T),
    Param(0x16, "temperature_C", "h", scale=0.01, lo=-60.0, hi=125.0),
    Param(0x18, "status", "B"),
])


def encode_request() -> bytes:
    """GET query for the whole telemetry table."""
    return TELEMETRY.encode_get()


def decode_request(data: bytes) -> tuple[str, ...]:
    """Names of the telemetry rows a GET query asks for."""
    return TELEMETRY.decode_get(data)


def encode_sample(msg: MagnetometerSample, seq: int) -> bytes:
    """REPLY query of the telemetry table."""
    bx, by, bz = msg.B_S_T
    return TELEMETRY.encode_values(RPARAM_REPLY, {
        "t_ns": msg.t_ns, "seq": seq, "B_x_T": bx, "B_y_T": by, "B_z_T": bz,
        "temperature_C": msg.temperature_C, "status": msg.status,
    })


def decode_sample(data: bytes) -> tuple[MagnetometerSample, int]:
    """Inverse of :func:`encode_sample`; returns ``(sample, seq)``."""
    v = TELEMETRY.decode_values(data, RPARAM_REPLY)
    msg = build(MagnetometerSample, t_ns=v["t_ns"],
                B_S_T=(float(v["B_x_T"]), float(v["B_y_T"]), float(v["B_z_T"])),
                temperature_C=v["temperature_C"], status=v["status"])
    return msg, int(v["seq"])
