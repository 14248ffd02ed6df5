"""GomSpace NanoTorque GSW-600 reaction wheel: rparam tables on CSP port 7.

One CSP node per wheel (the harness maps node address to ``wheel_id``).

- command table 1 (SET from the FSW): mode, torque and speed set-points;
- telemetry table 2 (GET from the FSW, REPLY from the wheel): speed, torque,
  motor current, status bits.

Scaling (our own, see docs/protocols.md): speed int32 in 0.01 rpm, torque
int16 in 0.1 µN m, current int16 in 0.1 mA. Limits: |speed command| ≤ 6000 rpm
and |torque command| ≤ 1.5 mN m (docs/model.md Table 1); telemetry accepts speeds
up to 6500 rpm and torques up to 3 mN m (overshoot is reported, not refused).
"""

from __future__ import annotations

from drivers.codecs.common import build
from drivers.codecs.rparam import (
    GS_CSP_PORT_RPARAM,
    RPARAM_REPLY,
    RPARAM_SET,
    Param,
    Table,
)
from vleo_hil.devices import GSW600_SPEED_MAX_rpm, GSW600_TORQUE_MAX_Nm
from vleo_hil.messages import WheelCommand, WheelMode, WheelSample

PORT = GS_CSP_PORT_RPARAM
#: command limits: the wheel's datasheet (vleo_hil/devices.py)
MAX_SPEED_RPM = GSW600_SPEED_MAX_rpm
MAX_TORQUE_NM = GSW600_TORQUE_MAX_Nm
#: resolution of the torque set-point (int16, 0.1 µN m): the wheel receives the command
#: rounded to it, an actuation error the FSW's filter budgets for (fsw/gnc/config.py).
TORQUE_LSB_NM = 1e-7
#: telemetry ranges (wider than the command limits: overshoot is reported, not refused)
TM_MAX_SPEED_RPM = 6500.0
TM_MAX_TORQUE_NM = 3e-3

COMMAND = Table(1, "gsw600.command", [
    Param(0x00, "t_ns", "Q"),
    Param(0x08, "seq", "H"),
    Param(0x0A, "mode", "B", lo=0, hi=2),
    Param(0x0B, "torque_Nm", "h", scale=TORQUE_LSB_NM, lo=-MAX_TORQUE_NM, hi=MAX_TORQUE_NM),
    Param(0x0D, "speed_rpm", "i", scale=0.01, lo=-MAX_SPEED_RPM, hi=MAX_SPEED_RPM),
])

TELEMETRY = Table(2, "gsw600.telemetry", [
    Param(0x00, "t_ns", "Q"),
    Param(0x08, "seq", "H"),
    Param(0x0A, "speed_rpm", "i", scale=0.01, lo=-TM_MAX_SPEED_RPM, hi=TM_MAX_SPEED_RPM),
    Param(0x0E, "torque_Nm", "h", scale=TORQUE_LSB_NM, lo=-TM_MAX_TORQUE_NM, hi=TM_MAX_TORQUE_NM),
    Param(0x10, "current_A", "h", scale=1e-4, lo=-3.0, hi=3.0),
    Param(0x12, "status", "B"),
])


def encode_command(msg: WheelCommand, seq: int) -> bytes:
    """SET query of the command table (``seq``: the FSW's u16 command counter)."""
    return COMMAND.encode_values(RPARAM_SET, {
        "t_ns": msg.t_ns, "seq": seq, "mode": int(msg.mode), "torque_Nm": msg.torque_Nm,
        "speed_rpm": msg.speed_rpm,
    })


def decode_command(data: bytes, *, wheel_id: int) -> tuple[WheelCommand, int]:
    """Inverse of :func:`encode_command`; returns ``(command, seq)``."""
    v = COMMAND.decode_values(data, RPARAM_SET)
    msg = build(WheelCommand, t_ns=v["t_ns"], wheel_id=wheel_id, mode=WheelMode(int(v["mode"])),
                torque_Nm=v["torque_Nm"], speed_rpm=v["speed_rpm"])
    return msg, int(v["seq"])


def encode_request() -> bytes:
    """GET query for the whole telemetry table."""
    return TELEMETRY.encode_get()


def decode_request(data: bytes) -> tuple[str, ...]:
    """Names of the telemetry rows a GET query asks for."""
    return TELEMETRY.decode_get(data)


def encode_sample(msg: WheelSample, seq: int) -> bytes:
    """REPLY query of the telemetry table (``seq``: the wheel's u16 telemetry counter)."""
    return TELEMETRY.encode_values(RPARAM_REPLY, {
        "t_ns": msg.t_ns, "seq": seq, "speed_rpm": msg.speed_rpm, "torque_Nm": msg.torque_Nm,
        "current_A": msg.current_A, "status": msg.status,
    })


def decode_sample(data: bytes, *, wheel_id: int) -> tuple[WheelSample, int]:
    """Inverse of :func:`encode_sample`; returns ``(sample, seq)``."""
    v = TELEMETRY.decode_values(data, RPARAM_REPLY)
    msg = build(WheelSample, t_ns=v["t_ns"], wheel_id=wheel_id, speed_rpm=v["speed_rpm"],
                torque_Nm=v["torque_Nm"], current_A=v["current_A"], status=v["status"])
    return msg, int(v["seq"])
