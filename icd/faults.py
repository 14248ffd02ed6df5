"""The fault vocabulary the FSW reports: the PPU's ``fault_flags`` bits.

One definition for the emulator that sets them (``sim_server.devices`` for the PPU's own
conditions, ``sim_server.faults`` for the injected ``ppu_*`` faults of docs/faults.md),
the FSW's monitor that names them in its events, and the ground that shows
``abep.fault_flags``.
"""

from __future__ import annotations

#: the emulated PPU's own conditions
PPU_FLAG_SETPOINT_CLAMPED = 0x01
PPU_FLAG_NO_FLOW = 0x02
PPU_FLAG_TM_OVERRANGE = 0x04
PPU_FLAG_POWER_OVER_SA = 0x08
#: raised under the injected ppu_* faults
PPU_FLAG_TRIP = 0x10
PPU_FLAG_VOLTAGE_LIMIT = 0x20
PPU_FLAG_FLAMEOUT = 0x40

#: (bit, name) of every fault_flags bit, in bit order
FAULT_BITS: tuple[tuple[int, str], ...] = (
    (PPU_FLAG_SETPOINT_CLAMPED, "setpoint clamped"), (PPU_FLAG_NO_FLOW, "no propellant flow"),
    (PPU_FLAG_TM_OVERRANGE, "telemetry over range"),
    (PPU_FLAG_POWER_OVER_SA, "power above the solar array"), (PPU_FLAG_TRIP, "tripped"),
    (PPU_FLAG_VOLTAGE_LIMIT, "voltage limited"), (PPU_FLAG_FLAMEOUT, "flame-out"))


def describe_fault_flags(flags: int) -> str:
    """``0x30 (tripped, voltage limited)``; unknown bits are shown as such."""
    names = [n for b, n in FAULT_BITS if flags & b]
    rest = flags & ~sum(b for b, _ in FAULT_BITS)
    if rest:
        names.append(f"unknown bits 0x{rest:x}")
    return f"0x{flags:02x} ({', '.join(names) or 'none'})"
