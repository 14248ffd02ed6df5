"""InvenSense MPU-3300 gyro on an IMU board node: rparam telemetry table on CSP port 7.

The IMU board's microcontroller reads the MPU-3300 registers and serves them
raw, as the chip gives them (telemetry table 2, GET / REPLY):

- rate per axis: int16 at 72.8 LSB/(°/s), the ±450 °/s full-scale range of the
  MPU-3300 datasheet (FS_SEL = 1);
- temperature: int16, T[°C] = raw / 340 + 36.53 (the MPU-6000-family register
  formula; assumed for the MPU-3300), limited to the −40 .. 105 °C rating;
- a uint32 sample counter kept by the board.
"""

from __future__ import annotations

import math

from drivers.codecs.common import build
from drivers.codecs.rparam import GS_CSP_PORT_RPARAM, RPARAM_REPLY, Param, Table
from vleo_hil.messages import GyroSample

PORT = GS_CSP_PORT_RPARAM
LSB_PER_DPS = 72.8
RATE_SCALE_RADPS = math.radians(1.0) / LSB_PER_DPS
TEMP_SCALE_C = 1.0 / 340.0
TEMP_OFFSET_C = 36.53

TELEMETRY = Table(2, "mpu3300.telemetry", [
    Param(0x00, "t_ns", "Q"),
    Param(0x08, "seq", "H"),
    Param(0x0A, "omega_x_radps", "h", scale=RATE_SCALE_RADPS),
    Param(0x0C, "omega_y_radps", "h", scale=RATE_SCALE_RADPS),
    Param(0x0E, "omega_z_radps", "h", scale=RATE_SCALE_RADPS),
    Param(0x10, "temperature_C", "h", scale=TEMP_SCALE_C, offset=TEMP_OFFSET_C,
          lo=-40.0, hi=105.0),
    Param(0x12, "counter", "I"),
])


def encode_request() -> bytes:
    """GET query for the whole telemetry table."""
    return TELEMETRY.encode_get()


def decode_request(data: bytes) -> tuple[str, ...]:
    """Names of the telemetry rows a GET query asks for."""
    return TELEMETRY.decode_get(data)


def encode_sample(msg: GyroSample, seq: int) -> bytes:
    """REPLY query of the telemetry table."""
    wx, wy, wz = msg.omega_B_radps
    return TELEMETRY.encode_values(RPARAM_REPLY, {
        "t_ns": msg.t_ns, "seq": seq, "omega_x_radps": wx, "omega_y_radps": wy,
        "omega_z_radps": wz, "temperature_C": msg.temperature_C, "counter": msg.counter,
    })


def decode_sample(data: bytes) -> tuple[GyroSample, int]:
    """Inverse of :func:`encode_sample`; returns ``(sample, seq)``."""
    v = TELEMETRY.decode_values(data, RPARAM_REPLY)
    msg = build(GyroSample, t_ns=v["t_ns"],
                omega_B_radps=(float(v["omega_x_radps"]), float(v["omega_y_radps"]),
                               float(v["omega_z_radps"])),
                temperature_C=v["temperature_C"], counter=v["counter"])
    return msg, int(v["seq"])
