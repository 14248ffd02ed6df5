"""Thruster power processing unit (PPU): rparam tables on CSP port 7.

- command table 1 (SET): screen-voltage set-point uint16 in 0.1 V
  (0 .. 3000 V) and an enable byte;
- telemetry table 2 (GET / REPLY): screen voltage uint16 in 0.1 V
  (0 .. 3500 V), beam current uint16 in 10 µA (0 .. 0.6 A), power uint16 in
  0.01 W (0 .. 600 W), enabled byte, fault flags uint16.

The PPU is not a GomSpace product; we give it the same rparam interface as the
other CSP nodes (layout our own, see docs/protocols.md).
"""

from __future__ import annotations

from drivers.codecs.common import build
from drivers.codecs.rparam import GS_CSP_PORT_RPARAM, RPARAM_REPLY, RPARAM_SET, Param, Table
from vleo_hil.messages import PpuCommand, PpuTelemetry

PORT = GS_CSP_PORT_RPARAM
MAX_SETPOINT_V = 3000.0  # docs/model.md section 6 voltage envelope 1000-3000 V

COMMAND = Table(1, "ppu.command", [
    Param(0x00, "t_ns", "Q"),
    Param(0x08, "seq", "H"),
    Param(0x0A, "voltage_setpoint_V", "H", scale=0.1, lo=0.0, hi=MAX_SETPOINT_V),
    Param(0x0C, "enable", "B", lo=0, hi=1),
])

TELEMETRY = Table(2, "ppu.telemetry", [
    Param(0x00, "t_ns", "Q"),
    Param(0x08, "seq", "H"),
    Param(0x0A, "voltage_V", "H", scale=0.1, lo=0.0, hi=3500.0),
    Param(0x0C, "beam_current_A", "H", scale=1e-5, lo=0.0, hi=0.6),
    Param(0x0E, "power_W", "H", scale=0.01, lo=0.0, hi=600.0),
    Param(0x10, "enabled", "B", lo=0, hi=1),
    Param(0x11, "fault_flags", "H"),
])


def encode_command(msg: PpuCommand, seq: int) -> bytes:
    """SET query of the command table."""
    return COMMAND.encode_values(RPARAM_SET, {
        "t_ns": msg.t_ns, "seq": seq, "voltage_setpoint_V": msg.voltage_setpoint_V,
        "enable": int(msg.enable),
    })


def decode_command(data: bytes) -> tuple[PpuCommand, int]:
    """Inverse of :func:`encode_command`; returns ``(command, seq)``."""
    v = COMMAND.decode_values(data, RPARAM_SET)
    msg = build(PpuCommand, t_ns=v["t_ns"], voltage_setpoint_V=v["voltage_setpoint_V"],
                enable=bool(v["enable"]))
    return msg, int(v["seq"])


def encode_request() -> bytes:
    """GET query for the whole telemetry table."""
    return TELEMETRY.encode_get()


def decode_request(data: bytes) -> tuple[str, ...]:
    """Names of the telemetry rows a GET query asks for."""
    return TELEMETRY.decode_get(data)


def encode_telemetry(msg: PpuTelemetry, seq: int) -> bytes:
    """REPLY query of the telemetry table."""
    return TELEMETRY.encode_values(RPARAM_REPLY, {
        "t_ns": msg.t_ns, "seq": seq, "voltage_V": msg.voltage_V,
        "beam_current_A": msg.beam_current_A, "power_W": msg.power_W,
        "enabled": int(msg.enabled), "fault_flags": msg.fault_flags,
    })


def decode_telemetry(data: bytes) -> tuple[PpuTelemetry, int]:
    """Inverse of :func:`encode_telemetry`; returns ``(telemetry, seq)``."""
    v = TELEMETRY.decode_values(data, RPARAM_REPLY)
    msg = build(PpuTelemetry, t_ns=v["t_ns"], voltage_V=v["voltage_V"],
                beam_current_A=v["beam_current_A"], power_W=v["power_W"],
                enabled=bool(v["enabled"]), fault_flags=v["fault_flags"])
    return msg, int(v["seq"])
