"""The PPU fault vocabulary: distinct single bits, named once, rendered for events."""

from __future__ import annotations

from icd import faults


def test_bits_are_distinct_single_bits_in_order() -> None:
    bits = [b for b, _ in faults.FAULT_BITS]
    assert all(b > 0 and b & (b - 1) == 0 for b in bits)
    assert bits == sorted(set(bits))
    assert len({n for _, n in faults.FAULT_BITS}) == len(bits)


def test_describe_names_known_and_unknown_bits() -> None:
    assert faults.describe_fault_flags(0) == "0x00 (none)"
    assert faults.describe_fault_flags(faults.PPU_FLAG_TRIP | faults.PPU_FLAG_VOLTAGE_LIMIT) \
        == "0x30 (tripped, voltage limited)"
    assert faults.describe_fault_flags(0x181) == "0x181 (setpoint clamped, unknown bits 0x180)"
