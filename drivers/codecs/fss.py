"""GomSpace NanoSense FSS fine sun sensor: rparam telemetry table on CSP port 7.

One CSP node per sensor (the harness maps node address to ``sensor_id``).
Telemetry table 2 (GET / REPLY): unit Sun vector in the sensor frame S, each
component int16 with ±32767 = ±1, and a validity byte (0 = no valid solution:
Sun outside the field of view, eclipse or albedo-dominated; 1 = valid). A valid
sample must be a unit vector within 1e-3.
"""

from __future__ import annotations

from drivers.codecs.common import build, check_unit
from drivers.codecs.rparam import GS_CSP_PORT_RPARAM, RPARAM_REPLY, Param, Table
from drivers.errors import DecodeError, EncodeError
from vleo_hil.messages import SunSensorSample

PORT = GS_CSP_PORT_RPARAM
UNIT_LSB = 1.0 / 32767.0
UNIT_TOL = 1e-3

TELEMETRY = Table(2, "fss.telemetry", [
    Param(0x00, "t_ns", "Q"),
    Param(0x08, "seq", "H"),
    Param(0x0A, "sun_x", "h", scale=UNIT_LSB, lo=-1.0, hi=1.0),
    Param(0x0C, "sun_y", "h", scale=UNIT_LSB, lo=-1.0, hi=1.0),
    Param(0x0E, "sun_z", "h", scale=UNIT_LSB, lo=-1.0, hi=1.0),
    Param(0x10, "valid", "B", lo=0, hi=1),
])


def encode_request() -> bytes:
    """GET query for the whole telemetry table."""
    return TELEMETRY.encode_get()


def decode_request(data: bytes) -> tuple[str, ...]:
    """Names of the telemetry rows a GET query asks for."""
    return TELEMETRY.decode_get(data)


def encode_sample(msg: SunSensorSample, seq: int) -> bytes:
    """REPLY query of the telemetry table."""
    if msg.valid:
        try:
            check_unit("sun_S", msg.sun_S, UNIT_TOL)
        except DecodeError as exc:
            raise EncodeError(f"fss: valid sample must be a unit vector ({exc.detail})") from None
    x, y, z = msg.sun_S
    return TELEMETRY.encode_values(RPARAM_REPLY, {
        "t_ns": msg.t_ns, "seq": seq, "sun_x": x, "sun_y": y, "sun_z": z,
        "valid": int(msg.valid),
    })


def decode_sample(data: bytes, *, sensor_id: int) -> tuple[SunSensorSample, int]:
    """Inverse of :func:`encode_sample`; returns ``(sample, seq)``."""
    v = TELEMETRY.decode_values(data, RPARAM_REPLY)
    sun = (float(v["sun_x"]), float(v["sun_y"]), float(v["sun_z"]))
    valid = bool(v["valid"])
    if valid:
        check_unit("sun_S", sun, UNIT_TOL)
    msg = build(SunSensorSample, t_ns=v["t_ns"], sensor_id=sensor_id, sun_S=sun, valid=valid)
    return msg, int(v["seq"])
